"""``refm batch``: every source x target x method (or a manifest's rows) into one output folder."""

from __future__ import annotations

import argparse
import sys

from refm_opt.batch.items import BACKENDS, FORMATS, METRICS, expand_items, read_manifest
from refm_opt.errors import InputError

EXIT_FAILED_ITEMS = 1
EXIT_INTERRUPTED = 130


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sources", nargs="+", metavar="GLOB", help="source clips (files or globs, quoted)")
    p.add_argument("--targets", nargs="+", metavar="GLOB", help="target characters (files or globs, quoted)")
    p.add_argument("--methods", default="copy",
                   help="comma-separated methods init[+refine][@mask][:free][/align] (default copy), e.g. copy,ik+direct")
    p.add_argument("--manifest", metavar="FILE", help="CSV or TOML list of items instead of --sources/--targets "
                                                      "(columns source, target, method, fps, frames, solver, steps, "
                                                      "mask, align, animation)")
    p.add_argument("-o", "--output", required=True, help="output folder (outputs, reports, summary, failures)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1: E_pen in a child, both cores)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", help="--backend ray: an existing cluster's address (default: a local Ray)")
    p.add_argument("--format", choices=FORMATS, default="auto", help="output format (auto: BVH for BVH targets, "
                                                                     "else GLB)")
    p.add_argument("--window", type=int, help="--refine direct window length in frames (one length: each target's "
                                              "solver Functions are built once)")
    p.add_argument("--metrics", choices=METRICS, default="fast",
                   help="per-item metrics: none, fast (Curv, foot skate, Sem_sim; default) or all (Pen as well)")


def run(args: argparse.Namespace) -> int:
    from refm_opt.batch.runner import run_batch
    from refm_opt.batch.worker import BatchSettings

    if args.manifest:
        if args.sources or args.targets:
            raise InputError("give either --manifest or --sources and --targets, not both")
        items = read_manifest(args.manifest)
    else:
        if not args.sources or not args.targets:
            raise InputError("refm batch needs --sources and --targets (or --manifest)")
        items = expand_items(args.sources, args.targets, [m.strip() for m in args.methods.split(",") if m.strip()])
    settings = BatchSettings(format=args.format, window=args.window, metrics=args.metrics)
    try:
        result = run_batch(items, args.output, settings, args.jobs, args.backend, args.address)
    except KeyboardInterrupt:
        print(f"refm: interrupted; the items finished are complete in {args.output} and a rerun resumes", file=sys.stderr)
        return EXIT_INTERRUPTED
    done = len(result.rows) - len(result.failed)
    print(f"{len(items)} items: {done} done, {result.skipped} already done, {len(result.failed)} failed "
          f"in {result.wall_s:.1f} s; summary in {args.output}/summary.md")
    if result.failed:
        print(f"failures: {args.output}/failures.csv", file=sys.stderr)
        return EXIT_FAILED_ITEMS
    return 0
