"""A long clip for benchmarks: shared CMU clips of one skeleton, resampled and concatenated.

``long_clip(data, fps=120, seconds=1200)`` takes the iClone clips of the
shared data (``cmu/iclone``) whose skeleton matches the first one's, in
name order, resamples each to ``fps``, and concatenates them (repeating the
list) until the clip lasts ``seconds``. Each clip keeps its own root path,
so the clip has a root jump at every seam, as a capture session cut into
takes does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from refm_opt.io.bvh import read_bvh
from refm_opt.resample import resample
from refm_opt.skeleton import Motion, Skeleton


def long_clip(data: Path, fps: float = 120.0, seconds: float = 1200.0) -> tuple[Skeleton, Motion, tuple]:
    """(skeleton, motion of ``round(fps * seconds)`` frames, channel layout) from the shared iClone clips."""
    paths = sorted((Path(data) / "cmu" / "iclone").glob("*.bvh"))
    if not paths:
        raise FileNotFoundError(f"no cmu/iclone/*.bvh under {data}")
    first = read_bvh(paths[0])
    want = int(round(fps * seconds))
    rot, root, total = [], [], 0
    clips = []
    for p in paths:
        c = first if p == paths[0] else read_bvh(p)
        if c.skeleton.names == first.skeleton.names:
            clips.append(resample(c.motion, fps))
    while total < want:
        for m in clips:
            take = min(m.num_frames, want - total)
            rot.append(m.rotations[:take])
            root.append(m.root_translation[:take])
            total += take
            if total >= want:
                break
    return first.skeleton, Motion(np.concatenate(rot), np.concatenate(root), fps), first.channels
