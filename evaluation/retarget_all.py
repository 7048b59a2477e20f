"""Retarget every shared CMU clip (both subsets) onto every preset and Quaternius character.

Runs the same code path as ``refm retarget`` (``retarget_files``), writes each
result to a scratch folder (kept with ``--keep``), appends one JSON line per
pair to ``DIR/results.jsonl`` and skips pairs already there (interrupt and
rerun to resume), then prints a table per character. Usage::

    python -m evaluation.retarget_all -o DIR [--data DIR] [--format bvh|glb] [--keep]
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from refm_opt.data_paths import ensure_character_files, shared_clips, shared_data
from refm_opt.errors import InputError
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.kinematics import motion_world
from refm_opt.pipeline import RetargetOptions, retarget, write_motion
from evaluation.script import run_script


def run_pair(clip_path: Path, target_path: Path, out_path: Path, clip_cache: dict, target_cache: dict) -> dict:
    """Retarget one pair and measure it; never raises for bad input (reports it)."""
    t0 = time.perf_counter()
    try:
        clip = clip_cache.get(clip_path) or clip_cache.setdefault(clip_path, load_clip(clip_path))
        target = target_cache.get(target_path) or target_cache.setdefault(target_path, load_target(target_path))
        result = retarget(clip, target, RetargetOptions())
        write_motion(out_path, result)
    except InputError as exc:
        return {"ok": False, "error": str(exc), "wall_time_s": time.perf_counter() - t0}
    pos, _ = motion_world(target.skeleton, result.motion)
    pos = pos[:, result.pair.target.mapping.to_rig[result.pair.target.mapping.to_rig >= 0]]  # canonical joints
    floor = float(target.character.vertices[:, 1].min()) if target.character is not None else 0.0
    return {
        "ok": True,
        "frames": result.motion.num_frames,
        "fps": result.motion.fps,
        "wall_time_s": time.perf_counter() - t0,
        "lowest_joint_m": float(pos[:, :, 1].min() - floor),  # over canonical joints, above the rest floor
        "highest_joint_m": float(pos[:, :, 1].max() - floor),
        "reference": result.report["reference_pose"],
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True, help="results folder")
    ap.add_argument("--data")
    ap.add_argument("--format", default="bvh", choices=("bvh", "glb"))
    ap.add_argument("--keep", action="store_true", help="keep the retargeted files")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    out = Path(args.output)
    scratch = out / "retargeted"
    chars = ensure_character_files(data, out / "characters")
    clips = shared_clips(data)
    log_path = out / "results.jsonl"
    done = set()
    if log_path.is_file():
        for line in log_path.read_text().splitlines():
            r = json.loads(line)
            done.add((r["clip"], r["character"]))
    # Clip-major order: each clip is read once and serves every character.
    todo = [(c, n) for c in clips for n in chars if (str(c.relative_to(data)), n) not in done]
    clip_cache: dict = {}
    target_cache: dict = {}  # every character is read once
    with log_path.open("a") as log:
        for clip_path, name in tqdm(todo, desc="pairs", unit="pair"):
            if clip_path not in clip_cache:
                clip_cache.clear()
            dest = scratch / name / f"{clip_path.stem}.{args.format}"
            row = {"clip": str(clip_path.relative_to(data)), "character": name}
            row.update(run_pair(clip_path, chars[name], dest, clip_cache, target_cache))
            if not args.keep and dest.exists():
                dest.unlink()
            log.write(json.dumps(row) + "\n")
            log.flush()
    if not args.keep:
        shutil.rmtree(scratch, ignore_errors=True)
    rows = [json.loads(line) for line in log_path.read_text().splitlines()]
    for r in rows:
        print(json.dumps(r))
    by_char = defaultdict(list)
    for r in rows:
        by_char[r["character"]].append(r)
    print(f"\n{'character':28s} {'pairs':>5s} {'ok':>4s} {'failed':>6s} {'frames':>7s} {'s/pair':>7s} "
          f"{'lowest m':>9s} {'highest m':>9s}")
    for name, rs in by_char.items():
        ok = [r for r in rs if r["ok"]]
        frames = sum(r["frames"] for r in ok)
        t = np.mean([r["wall_time_s"] for r in ok]) if ok else float("nan")
        low = min((r["lowest_joint_m"] for r in ok), default=float("nan"))
        high = max((r["highest_joint_m"] for r in ok), default=float("nan"))
        print(f"{name:28s} {len(rs):5d} {len(ok):4d} {len(rs) - len(ok):6d} {frames:7d} {t:7.2f} {low:9.3f} {high:9.3f}")
    failed = [r for r in rows if not r["ok"]]
    for r in failed:
        print(f"FAILED {r['clip']} -> {r['character']}: {r['error']}")


if __name__ == "__main__":
    run_script(main)
