"""Where standard Pen comes from: its hits per query group and kind, per method, and what a refinement can reach.

Every hit of standard Pen (a query vertex behind the normal plane of its
nearest reference vertex; ``evaluation.penetration``) falls in one of four
*kinds*, by where the query vertex and its nearest reference vertex lie:

- ``near``: the query vertex is in the group's near band, within
  ``PenConfig.query_radius`` x root bone length of the group's root joint
  (shoulder, hip, head joint), where the skin of the limb runs into the body;
- ``junction``: far band, nearest reference vertex in the part adjacent to
  the group's root (``body_regions.GROUP_JUNCTION``: the armpit for an arm,
  the groin and buttocks for a leg, the neck for the head): skin folding;
- ``border``: far band, nearest reference vertex on the open border of the
  reference surface left without the group and its junction (where the sign
  is close to random, see ``evaluation.penetration``);
- ``other``: every remaining hit, the ones the strict variant is built to
  keep: a limb in the torso, a limb in another limb, the chin in the chest.

The strict variant drops the first three kinds. Reading the table: a
refinement that removed every hit of some kinds and changed nothing else
would lower standard Pen by the baseline's share of those kinds; the
``reachable`` line prints that ceiling for the ``other`` hits, for
``other`` and ``border``, for every far-band hit of the limbs (all that the
default mask can move) and for every far-band hit but the head's on the
neck (``reachable_shares``). The head's far band is nearly the whole head
(its root bone, the neck, is short), and its hits on the neck skin follow
the head's pitch: looking up raises them, looking down lowers them.

The script counts hit vertex-frames over clips x preset characters (the
dataset protocol: first ``--max-frames`` frames at ``--fps``), one JSON line
per pair and method into ``--out`` (an interrupted run resumes from it),
then prints each (group, kind)'s share of the baseline's total and the
change against the baseline. Usage::

    python -m evaluation.pen_breakdown [--clips 8 | --clips all] [--presets average,heavy,... | --presets all]
        [--methods copy,copy+direct] [--out FILE.jsonl] [--characters DIR] [--data DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from evaluation.dataset import retarget_pair, read_rows
from evaluation.penetration import PenetrationMetric
from refm_opt.data_paths import ensure_character_files, shared_clips, shared_data, spread
from refm_opt.io.loaders import load_clip, load_target
from evaluation.script import run_script

HIT_KINDS = ("near", "junction", "border", "other")
FAR_KINDS = HIT_KINDS[1:]


def hit_kind_counts(metric: PenetrationMetric, hit_reference: np.ndarray) -> dict[str, dict[str, int]]:
    """Hit vertex-frames per group and kind (module notes) from a ``PenResult.hit_reference`` (T, N)."""
    out = {}
    for k, (g, sets) in enumerate(metric.groups.items()):
        ref = hit_reference[:, metric.query_group_index == k]  # (T, Q): the group's points in ``sets.query`` order
        hit = ref >= 0
        safe = np.maximum(ref, 0)
        far = hit & sets.strict_query[None]
        junction = far & (metric.regions.parts[safe] == sets.junction)
        border = far & ~junction & sets.border[safe]
        out[g] = {"near": int((hit & ~sets.strict_query[None]).sum()), "junction": int(junction.sum()),
                  "border": int(border.sum()), "other": int((far & ~junction & ~border).sum())}
    return out


def _measure(metric: PenetrationMetric, motion) -> dict:
    """One row's measurements: limb Pen, Pen strict, Pen and the hit kinds of ``motion``."""
    result = metric.evaluate(motion, keep_flags=True)
    return {"pen_limb": result.pen_limb, "pen_strict": result.pen_strict, "pen": result.pen, "frames": motion.num_frames,
            "query_vertices": metric.num_query[0], "hits": hit_kind_counts(metric, result.hit_reference)}


def run(jobs: list[tuple[str, Path, Path]], methods: list[str], out: Path | None, fps: float, max_frames: int) -> list[dict]:
    """Rows (one per job and method) for ``jobs`` of (preset, character file, clip file); ``out`` appends and resumes.

    Rows of ``out`` measured with another ``fps`` or ``max_frames`` are kept in the file but neither reused nor returned.
    """
    protocol = {"fps": fps, "max_frames": max_frames}
    rows = [r for r in read_rows(out) if all(r.get(k) == v for k, v in protocol.items())] if out is not None else []
    done = {(r["target"], r["source"], r["method"]) for r in rows}
    metrics: dict[str, PenetrationMetric] = {}
    targets: dict[str, object] = {}
    log = out.open("a") if out is not None else None
    try:
        for preset, character, clip_path in tqdm(jobs, desc="pairs", unit="pair"):
            todo = [m for m in methods if (preset, str(clip_path), m) not in done]
            if not todo:
                continue
            if preset not in targets:
                targets[preset] = load_target(character)
            clip = load_clip(clip_path)
            for method in todo:
                r = retarget_pair(clip, targets[preset], method, fps, max_frames)
                if preset not in metrics:
                    metrics[preset] = PenetrationMetric(targets[preset].character, r.pair.target.mapping)
                row = {"target": preset, "source": str(clip_path), "method": method, **protocol,
                       **_measure(metrics[preset], r.motion)}
                rows.append(row)
                if log is not None:
                    log.write(json.dumps(row) + "\n")
                    log.flush()
    finally:
        if log is not None:
            log.close()
    return rows


def totals(rows: list[dict], method: str) -> dict[tuple[str, str], int]:
    """Hit vertex-frames per (group, kind) of ``method`` summed over its rows."""
    out: dict[tuple[str, str], int] = {}
    for r in rows:
        if r["method"] == method:
            for g, kinds in r["hits"].items():
                for kind, n in kinds.items():
                    out[(g, kind)] = out.get((g, kind), 0) + n
    return out


def reachable_shares(counts: dict[tuple[str, str], int]) -> dict[str, float]:
    """Shares of a method's standard-Pen hits (``totals``) in reach of a refinement, from the strictest reading to the widest.

    ``other``: the hits strict Pen keeps; ``other_border``: with the open-border hits; ``limbs_far``: every
    far-band hit of the arms and legs, all that a refinement of the limbs-only mask (``core22_limbs``: the neck
    and head stay as they are) could remove; ``far_but_head_junction``: every far-band hit except the head's on the
    neck skin (whose count follows the head's pitch, not contact).
    """
    whole = max(sum(counts.values()), 1)

    def share(keep) -> float:
        return sum(n for (g, k), n in counts.items() if keep(g, k)) / whole

    return {"other": share(lambda g, k: k == "other"),
            "other_border": share(lambda g, k: k in ("other", "border")),
            "limbs_far": share(lambda g, k: k in FAR_KINDS and g != "head"),
            "far_but_head_junction": share(lambda g, k: k in FAR_KINDS and not (g == "head" and k == "junction"))}


def report(rows: list[dict], methods: list[str]) -> None:
    """Print JSON lines and tables: per (group, kind) counts, share of the baseline, change; the kind totals; mean Pen
    and Pen strict per method; the reachable ceilings."""
    base = methods[0]
    per = {m: totals(rows, m) for m in methods}
    whole = max(sum(per[base].values()), 1)
    pairs = {m: sum(r["method"] == m for r in rows) for m in methods}
    print(json.dumps({"pairs": pairs, "baseline_hits": whole}))
    head = f"{'group':10s} {'kind':8s} " + " ".join(f"{m:>14s}" for m in methods) + f" {'share':>7s}"
    print("\n" + head + "".join(f" {m + ' vs ' + base:>18s}" for m in methods[1:]))

    def line(group: str, kind: str, counts: dict[str, int]) -> None:
        b = counts[base]
        print(json.dumps({"group": group, "kind": kind, "share_of_baseline": b / whole, **counts}))
        changes = "".join(f" {100.0 * (counts[m] - b) / max(b, 1):+17.2f}%" for m in methods[1:])
        print(f"{group:10s} {kind:8s} " + " ".join(f"{counts[m]:14d}" for m in methods) + f" {100.0 * b / whole:6.1f}%" + changes)

    for key in sorted(per[base]):
        line(*key, {m: per[m].get(key, 0) for m in methods})
    for kind in HIT_KINDS:
        line("all", kind, {m: sum(n for (_, k), n in per[m].items() if k == kind) for m in methods})
    line("all", "total", {m: sum(per[m].values()) for m in methods})
    kinds = ("pen_limb", "pen_strict", "pen")
    print(f"\n{'method':18s} {'pairs':>6s}" + "".join(f" {k:>10s} {'vs base':>8s}" for k in kinds))
    means = {m: {k: float(np.mean([r[k] for r in rows if r["method"] == m and k in r] or [np.nan])) for k in kinds}
             for m in methods}
    for m in methods:
        print(json.dumps({"method": m, "pairs": pairs[m], **means[m]}))
        change = {k: 100.0 * (means[m][k] / means[base][k] - 1.0) for k in kinds}
        print(f"{m:18s} {pairs[m]:6d}" + "".join(f" {means[m][k]:10.4f} {change[k]:+7.1f}%" for k in kinds))
    reach = reachable_shares(per[base])
    print(json.dumps({"reachable": reach}))
    print(f"reachable: a refinement that removed every 'other' hit of {base} and changed nothing else would lower its "
          f"standard Pen by {100.0 * reach['other']:.1f}%; every 'other' and 'border' hit: {100.0 * reach['other_border']:.1f}%; "
          f"every far-band hit of the limbs: {100.0 * reach['limbs_far']:.1f}%; "
          f"every far-band hit but the head's on the neck: {100.0 * reach['far_but_head_junction']:.1f}%")
    print("(hit vertex-frames of standard Pen; share: of the baseline's total; kinds: see the module notes)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--clips", default="8", help="number of clips spread over the shared set, or 'all'")
    ap.add_argument("--presets", default="average,heavy,petite_female,toddler", help="comma-separated, or 'all'")
    ap.add_argument("--methods", default="copy,copy+direct", help="init[+refine][@mask][/align] names; the first is the baseline")
    ap.add_argument("--max-frames", type=int, default=120)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--out", help="JSON lines file: rows are appended, and a rerun skips the pairs it holds")
    ap.add_argument("--characters", help="folder for the generated preset characters (default: ./characters)")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    clips = spread(shared_clips(data), None if args.clips == "all" else int(args.clips))
    chars = ensure_character_files(data, Path(args.characters or "characters"), presets_only=True)
    presets = list(chars) if args.presets == "all" else args.presets.split(",")
    unknown = [p for p in presets if p not in chars]
    if unknown:
        ap.error(f"unknown presets {unknown}; known: {', '.join(chars)}")
    methods = args.methods.split(",")
    jobs = [(p, chars[p], c) for p in presets for c in clips]
    out = Path(args.out) if args.out else None
    rows = run(jobs, methods, out, args.fps, args.max_frames)
    wanted = {(p, str(c)) for p, _, c in jobs}
    report([r for r in rows if (r["target"], r["source"]) in wanted], methods)


if __name__ == "__main__":
    run_script(main)
