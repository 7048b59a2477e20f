"""Time resampling and cropping of motions."""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.skeleton import Motion


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` sampled at ``fps`` over the same duration (slerp for rotations, linear for translations).

    Returns T' = floor((T - 1) * fps / motion.fps + 1e-6) + 1 frames; the
    same motion when ``fps`` equals its rate.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if abs(fps - motion.fps) < 1e-9:
        return motion
    T = motion.num_frames
    n = int(np.floor((T - 1) * fps / motion.fps + 1e-6)) + 1
    src_t = np.arange(n) * motion.fps / fps
    k = np.clip(np.floor(src_t).astype(np.int64), 0, max(T - 2, 0))
    u = np.clip(src_t - k, 0.0, 1.0) if T > 1 else np.zeros(n)
    k1 = np.minimum(k + 1, T - 1)
    rot = quat.slerp(motion.rotations[k], motion.rotations[k1], np.broadcast_to(u[:, None], (n, motion.num_joints)))
    lerp = lambda a: a[k] + u.reshape((-1,) + (1,) * (a.ndim - 1)) * (a[k1] - a[k])  # noqa: E731
    jt = None if motion.joint_translations is None else lerp(motion.joint_translations)
    return Motion(rot, lerp(motion.root_translation), fps, jt)


def parse_frame_range(text: str, num_frames: int) -> tuple[int, int]:
    """``"A:B"`` (Python slice bounds, either side optional) -> (start, stop) clipped to the clip.

    Raises ``ValueError`` for malformed text or an empty range.
    """
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"frame range must look like A:B, got {text!r}")
    try:
        a = int(parts[0]) if parts[0].strip() else 0
        b = int(parts[1]) if parts[1].strip() else num_frames
    except ValueError:
        raise ValueError(f"frame range must hold integers, got {text!r}") from None
    start, stop, _ = slice(a, b).indices(num_frames)
    if stop <= start:
        raise ValueError(f"frame range {text!r} selects no frame of a {num_frames}-frame clip")
    return start, stop
