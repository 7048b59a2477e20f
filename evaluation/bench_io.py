"""Benchmark: read times of the largest shared BVH and the largest glTF/GLB characters.

Prints one JSON line per file, then a table. Usage::

    python -m evaluation.bench_io [--data DIR] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from refm_opt.data_paths import shared_clips, shared_data
from refm_opt.characters.mpfb2 import preset_character
from refm_opt.io.bvh import read_bvh
from refm_opt.io.gltf_read import read_gltf_character
from refm_opt.io.gltf_write import write_glb
from evaluation.script import run_script


def file_bytes(path: Path) -> int:
    """Size of a file plus its ``.bin`` buffer beside it (for ``.gltf``)."""
    extra = path.with_suffix(".bin")
    return path.stat().st_size + (extra.stat().st_size if path.suffix == ".gltf" and extra.is_file() else 0)


def time_call(fn, repeats: int) -> list[float]:
    """Wall times (s) of ``repeats`` calls of ``fn``."""
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    largest_bvh = max(shared_clips(data), key=lambda p: p.stat().st_size)
    gltfs = sorted((data / "characters").rglob("*.gltf"), key=file_bytes)
    rows = []
    clip = read_bvh(largest_bvh)
    times = time_call(lambda: read_bvh(largest_bvh), args.repeats)
    rows.append({"file": str(largest_bvh), "kind": "bvh", "frames": clip.motion.num_frames,
                 "joints": clip.skeleton.num_joints, "bytes": file_bytes(largest_bvh),
                 "best_s": min(times), "median_s": statistics.median(times)})
    with tempfile.TemporaryDirectory() as tmp:
        glb = Path(tmp) / "slim_tall.glb"
        ch = preset_character(data / "mpfb2", "slim_tall")
        write_glb(glb, ch.skeleton, ch)
        for path in [gltfs[-1], glb]:
            c = read_gltf_character(path)
            times = time_call(lambda p=path: read_gltf_character(p), args.repeats)
            rows.append({"file": str(path if path != glb else "generated:slim_tall.glb"), "kind": path.suffix[1:],
                         "vertices": c.num_vertices, "joints": c.skeleton.num_joints, "bytes": file_bytes(path),
                         "best_s": min(times), "median_s": statistics.median(times)})
    for r in rows:
        print(json.dumps(r))
    print(f"\n{'file':60s} {'kind':5s} {'size MB':>8s} {'best s':>8s} {'median s':>9s}")
    for r in rows:
        print(f"{Path(r['file']).name:60s} {r['kind']:5s} {r['bytes'] / 1e6:8.2f} {r['best_s']:8.3f} {r['median_s']:9.3f}")


if __name__ == "__main__":
    run_script(main)
