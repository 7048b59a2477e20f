"""Dataset run over the shared data: every CMU clip onto every preset character, per method.

Writes ``DIR/results.jsonl`` (one line per pair, resumable), ``DIR/tables.md``
(means per method, per character, per clip subset; paired deltas against the
baseline with 95% cluster-bootstrap intervals over characters) and prints the
same. ``--config FILE`` runs every pair with the settings of a ``refm retarget
--config`` TOML file (energy weights, solver, E_pen sampling...); the folder
records them in ``DIR/config.json`` and refuses to resume with other ones.
Usage::

    python -m evaluation.run_dataset -o DIR [--methods copy[,copy+direct[,copy+direct@all]]] [--baseline copy]
        [--max-frames 120] [--fps 30] [--clips N] [--quaternius] [--refresh foot_skate] [--config FILE]
        [--data DIR]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from refm_opt.config import RetargetConfig
from refm_opt.data_paths import ensure_character_files, shared_clips, shared_data, spread
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_text
from refm_opt.io.config_file import read_retarget_config
from evaluation.dataset import Pair, deltas_table, paired_deltas, refresh_rows, run_pairs, summary_table
from evaluation.script import run_script

DELTA_METRICS = ("pen_limb", "pen_strict", "pen", "curv", "foot_skate", "foot_skate_weighted", "floor_pen", "sem_sim")


def record_config(out: Path, config: RetargetConfig) -> None:
    """Write ``out/config.json`` (``config.report()``), or check it against the one there; a folder with results
    and no such file holds default settings. A mismatch is an error naming the file: its rows would be
    resumed, not rerun, under settings they were not measured with."""
    path = out / "config.json"
    as_json = lambda c: json.loads(json.dumps(c.report()))  # noqa: E731 - tuples as JSON reads them back
    report = as_json(config)
    if path.is_file():
        recorded = json.loads(path.read_text())
    else:
        recorded = as_json(RetargetConfig()) if (out / "results.jsonl").is_file() else report
    if recorded != report:
        raise InputError("this folder holds results of other settings; use another -o or the same --config", path)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(report, indent=2) + "\n")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--data")
    ap.add_argument("--methods", default="copy", help="comma-separated init[+refine][@mask][:free][/align] names")
    ap.add_argument("--baseline", default="copy")
    ap.add_argument("--max-frames", type=int, default=120, help="first N frames of each clip (after --fps)")
    ap.add_argument("--fps", type=float, default=30.0, help="resample clips to this rate first")
    ap.add_argument("--clips", type=int, help="only N clips spread over the shared set (default: all)")
    ap.add_argument("--quaternius", action="store_true", help="also the two Quaternius characters")
    ap.add_argument("--refresh", help="comma-separated joint-space metrics (curv, foot_skate, foot_skate_weighted) to "
                                      "recompute for the rows already in DIR, after their definition changed")
    ap.add_argument("--config", metavar="FILE", help="retargeting settings (TOML, as refm retarget --config)")
    args = ap.parse_args(argv)
    data = shared_data(args.data)
    out = Path(args.output)
    config = RetargetConfig() if args.config is None else read_retarget_config(args.config)
    record_config(out, config)
    chars = ensure_character_files(data, out / "characters", presets_only=not args.quaternius)
    # Clip-major order: run_pairs reads each clip once.
    pairs = [Pair(str(c), name, str(path), method, c.parent.name)
             for c in spread(shared_clips(data), args.clips) for name, path in chars.items() for method in args.methods.split(",")]
    if args.refresh:
        refresh_rows(out / "results.jsonl", args.refresh.split(","), fps=args.fps, max_frames=args.max_frames,
                     config=config)
    rows = run_pairs(pairs, out / "results.jsonl", fps=args.fps, max_frames=args.max_frames, config=config)
    sections = [("Mean per method", summary_table(rows, "method")),
                ("Mean per character", summary_table(rows, "target/method")),
                ("Mean per clip subset", summary_table(rows, "group/method"))]
    deltas = [d for m in DELTA_METRICS for d in paired_deltas(rows, args.baseline, m)]
    if deltas:
        sections.append((f"Paired deltas vs {args.baseline} (95% cluster bootstrap over characters)", deltas_table(deltas)))
    text = "\n\n".join(f"## {title}\n\n{table}" for title, table in sections)
    (out / "tables.md").write_text(text + "\n")
    failed = [r for r in rows if not r.get("ok")]
    print(json.dumps({"pairs": len(rows), "failed": len(failed), "deltas": deltas}))
    print(text)
    for r in failed:
        print(f"FAILED {r['source']} -> {r['target']} ({r['method']}): {r['error']}")


if __name__ == "__main__":
    run_script(main)
