"""Dataset runs: many (source, target, method) pairs -> JSON lines -> tables with bootstrap intervals.

``run_pairs`` retargets each pair with its method (``init``, ``init+refine``,
``init+refine@mask``, ``:free`` for a refinement without the contact hold,
any of them with ``/align``, e.g. ``copy``, ``copy+direct``, ``copy+direct@all``,
``ik+direct:free`` or ``copy/rest``; ``refm_opt.methods.method_options``), measures it (``MotionEvaluator``) and
appends one JSON line per pair; pairs already in the file are skipped, so an
interrupted run resumes. ``refresh_rows`` recomputes chosen joint-space
metrics of the rows already there, after such a metric's definition changed. ``summary_table`` gives the mean per method (and per
group), ``paired_deltas`` the mean paired difference to a baseline method
with a 95% cluster-bootstrap interval that resamples target characters (the
report's statistical protocol: pairs of one character are not independent).
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from evaluation.metrics import MotionEvaluator
from evaluation.motion_metrics import curvature, foot_skating, foot_skating_weighted
from refm_opt.config import RetargetConfig
from refm_opt.io.atomic import atomic_write_text
from refm_opt.errors import InputError
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.methods import method_options
from refm_opt.pipeline import retarget

METRICS = ("pen_limb", "pen_strict", "pen", "rest_pen_limb", "rest_pen_strict", "rest_pen", "curv", "foot_skate",
           "foot_skate_weighted", "floor_pen", "sem_sim", "mse", "time_s")


@dataclass(frozen=True)
class Pair:
    """One job: retarget ``source`` onto ``target_path`` (named ``target``) with ``method``; ``group`` for breakdowns."""

    source: str
    target: str
    target_path: str
    method: str = "copy"
    group: str = ""

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.source, self.target, self.method)


def retarget_pair(clip, target, method: str, fps: float | None, max_frames: int | None,
                  config: RetargetConfig | None = None):
    """``retarget`` of one pair with the run's frame selection (resampled to ``fps``, the first ``max_frames``)
    and settings ``config`` (default: the defaults)."""
    frames = None
    if max_frames:
        rate = fps or clip.motion.fps
        frames = f"0:{int(np.floor((max_frames - 1) * clip.motion.fps / rate + 1e-6)) + 1}"
    return retarget(clip, target, method_options(method, frames, fps, config))


def run_pairs(pairs: list[Pair], out_path: str | Path, fps: float | None = None, max_frames: int | None = None,
              config: RetargetConfig | None = None) -> list[dict]:
    """Run every pair not yet in ``out_path`` (JSON lines), appending as it goes; returns all rows.

    Clips are resampled to ``fps`` (default: their own) and cut to their first ``max_frames`` frames at that rate;
    ``config``: the retargeting settings (default: the defaults).
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    done = {tuple(r[k] for k in ("source", "target", "method")) for r in read_rows(out_path)}
    todo = [p for p in pairs if p.key not in done]
    targets: dict[str, tuple] = {}
    clips: dict[str, object] = {}
    with out_path.open("a") as log:
        for pair in tqdm(todo, desc="pairs", unit="pair"):
            row = asdict(pair)
            t0 = time.perf_counter()
            try:
                if pair.target_path not in targets:
                    tgt = load_target(pair.target_path)
                    if tgt.character is None:
                        raise InputError("dataset targets need a skinned mesh", pair.target_path)
                    targets[pair.target_path] = (tgt, None)
                tgt, evaluator = targets[pair.target_path]
                if pair.source not in clips:
                    clips.clear()
                    clips[pair.source] = load_clip(pair.source)
                clip = clips[pair.source]
                result = retarget_pair(clip, tgt, pair.method, fps, max_frames, config)
                row["time_s"] = time.perf_counter() - t0
                if evaluator is None:
                    evaluator = MotionEvaluator(tgt.character, result.pair.target.mapping)
                    targets[pair.target_path] = (tgt, evaluator)
                src = result.pair.source
                row.update(evaluator.evaluate(result.motion, (src.skeleton, src.mapping, src.motion)))
                row["ok"] = True
            except InputError as exc:
                row.update(ok=False, error=str(exc))
            log.write(json.dumps(row) + "\n")
            log.flush()
    return read_rows(out_path)


# Recomputable without the mesh metrics: (skeleton, mapping, motion, floor height, source) -> value, with
# source = (skeleton, mapping, motion) of the source as retargeted.
JOINT_METRICS = {
    "curv": lambda sk, m, motion, floor, source: curvature(sk, m, motion),
    "foot_skate": lambda sk, m, motion, floor, source: foot_skating(sk, m, motion, source),
    "foot_skate_weighted": lambda sk, m, motion, floor, source: foot_skating_weighted(sk, m, motion, floor),
}


def refresh_rows(out_path: str | Path, names: list[str], fps: float | None = None,
                 max_frames: int | None = None, config: RetargetConfig | None = None) -> list[dict]:
    """Recompute the joint-space metrics ``names`` (``JOINT_METRICS``) of every measured row of ``out_path``.

    For a metric whose definition changed: each pair is retargeted again as ``run_pairs`` did (same
    ``fps`` and ``max_frames``) and only those fields are replaced; the file is rewritten atomically.
    """
    unknown = [n for n in names if n not in JOINT_METRICS]
    if unknown:
        raise InputError(f"cannot refresh {unknown}; refreshable: {sorted(JOINT_METRICS)}")
    rows = read_rows(out_path)
    targets: dict[str, object] = {}
    clips: dict[str, object] = {}
    for row in tqdm(rows, desc="refresh", unit="pair"):
        if not row.get("ok"):
            continue
        if row["target_path"] not in targets:
            loaded = load_target(row["target_path"])
            targets[row["target_path"]] = (loaded, float(loaded.character.vertices[:, 1].min()))
        tgt, floor = targets[row["target_path"]]
        if row["source"] not in clips:
            clips.clear()
            clips[row["source"]] = load_clip(row["source"])
        result = retarget_pair(clips[row["source"]], tgt, row["method"], fps, max_frames, config)
        src = result.pair.source
        for name in names:
            row[name] = JOINT_METRICS[name](tgt.skeleton, result.pair.target.mapping, result.motion, floor,
                                            (src.skeleton, src.mapping, src.motion))
    atomic_write_text(Path(out_path), "".join(json.dumps(r) + "\n" for r in rows))
    return rows


def read_rows(path: str | Path) -> list[dict]:
    """The JSON lines of a results file (empty if it does not exist)."""
    path = Path(path)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def summary_table(rows: list[dict], by: str = "method", metrics: tuple[str, ...] = METRICS) -> str:
    """Markdown table of metric means per value of ``by`` (``method``, ``target``, ``group``, or ``target/method``)."""
    cells = defaultdict(list)
    for r in rows:
        if r.get("ok"):
            key = "/".join(str(r[k]) for k in by.split("/"))
            cells[key].append(r)
    shown = [m for m in metrics if any(r.get(m) is not None for rs in cells.values() for r in rs)]
    lines = [f"| {by} | n | " + " | ".join(shown) + " |", "|---|---:|" + "---:|" * len(shown)]
    for key in sorted(cells):
        rs = cells[key]
        vals = [_mean([r.get(m) for r in rs]) for m in shown]
        lines.append(f"| {key} | {len(rs)} | " + " | ".join("" if v is None else f"{v:.4f}" for v in vals) + " |")
    return "\n".join(lines)


def cluster_bootstrap(deltas: np.ndarray, clusters: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of the mean of ``deltas`` (N,), resampling whole ``clusters`` (N,) with replacement."""
    rng = np.random.default_rng(seed)
    ids = np.unique(clusters)
    sums = np.array([deltas[clusters == c].sum() for c in ids])
    counts = np.array([(clusters == c).sum() for c in ids])
    draws = rng.integers(0, ids.size, size=(n_boot, ids.size))
    means = sums[draws].sum(axis=1) / counts[draws].sum(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def paired_deltas(rows: list[dict], baseline: str, metric: str, n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """Per method other than ``baseline``: mean of (method - baseline) over matched (source, target) pairs,
    relative change, and a 95% cluster-bootstrap interval over target characters."""
    base = {(r["source"], r["target"]): r[metric] for r in rows
            if r.get("ok") and r["method"] == baseline and r.get(metric) is not None}
    out = []
    for method in sorted({r["method"] for r in rows} - {baseline}):
        pairs = [(r["target"], r[metric] - base[(r["source"], r["target"])], base[(r["source"], r["target"])])
                 for r in rows if r.get("ok") and r["method"] == method and r.get(metric) is not None
                 and (r["source"], r["target"]) in base]
        if not pairs:
            continue
        clusters = np.array([p[0] for p in pairs])
        deltas = np.array([p[1] for p in pairs])
        base_mean = float(np.mean([p[2] for p in pairs]))
        lo, hi = cluster_bootstrap(deltas, clusters, n_boot, seed)
        out.append({"method": method, "baseline": baseline, "metric": metric, "n": len(pairs),
                    "clusters": int(np.unique(clusters).size), "delta": float(deltas.mean()),
                    "relative": float(deltas.mean() / base_mean) if base_mean else None, "ci95": [lo, hi]})
    return out


def deltas_table(deltas: list[dict]) -> str:
    """Markdown table of ``paired_deltas`` results."""
    lines = ["| method | metric | n | clusters | delta | relative | 95% CI |", "|---|---|---:|---:|---:|---:|---|"]
    for d in deltas:
        rel = "" if d["relative"] is None else f"{100 * d['relative']:+.1f}%"
        lines.append(f"| {d['method']} vs {d['baseline']} | {d['metric']} | {d['n']} | {d['clusters']} | "
                     f"{d['delta']:+.4f} | {rel} | [{d['ci95'][0]:+.4f}, {d['ci95'][1]:+.4f}] |")
    return "\n".join(lines)
