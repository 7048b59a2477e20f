"""The throughput run's refinements (``runtime_scaling``), in this process or with the clips split over several
processes (``compare_runtime --batch-processes N``).

A set of clips is refined fastest by one process per core (measured in the README's learned-field section,
against one clip after another with the E_pen child). This is the throughput run of
``runtime_scaling`` in that form, for both methods alike: the clips are dealt into ``jobs`` equal shares, one
spawned process per share, each pinned to one thread with E_pen in process (as ``refm batch --jobs N``
workers run). ``direct`` refines its share one clip after another; ``learned`` through
``refine_learned_batch`` in groups of the batch size. Every process first builds (one untimed run per target
of its share), then all start together at a barrier; clips per second is all the clips over the time from the
first start to the last end.
"""

from __future__ import annotations

import multiprocessing
import time
import traceback
from dataclasses import replace

import numpy as np

from refm_opt.config import RetargetConfig
from refm_opt.pipeline import RetargetOptions
from refm_opt.refine_direct import refine_direct

WAIT_S = 1800.0  # the most a share may take before the run is abandoned


def throughput_options(steps: int, pen_worker: bool = True) -> RetargetOptions:
    """The scaling runs' options: IK, learned refinement at K = ``steps``, E_pen in a child or in process."""
    config = RetargetConfig().with_overrides(steps=steps)
    if not pen_worker:
        config = replace(config, refine=replace(config.refine, pen=replace(config.refine.pen, worker=False)))
    return RetargetOptions(init="ik", refine="learned", config=config)


def refine_clips(method: str, clips: list, size: int, field_path, options: RetargetOptions) -> list[dict]:
    """The refinement reports of ``clips``: ``direct`` one by one, ``learned`` in groups of ``size``."""
    if method == "direct":
        return [refine_direct(p, m, options.config.refine)[1] for p, m in clips]
    from learned.field.refine import refine_learned_batch

    return [r for a in range(0, len(clips), size) for _, r in refine_learned_batch(clips[a:a + size], options, field_path)]


def _share(method: str, clips: list, size: int, field_path, steps: int, barrier, results) -> None:
    """A worker process: build, wait at ``barrier``, refine ``clips``; put (start, end, final energies) or an error."""
    from refm_opt.batch.worker import start_worker
    from refm_opt.processes import exit_with_parent

    exit_with_parent()
    start_worker(1)  # one thread, as ``refm batch`` workers: before torch loads
    try:
        options = throughput_options(steps, pen_worker=False)
        refine_clips(method, list({c[0].target.path: c for c in clips}.values()), size, field_path, options)
        barrier.wait()
        start = time.time()  # wall clock: comparable across the processes
        reports = refine_clips(method, clips, size, field_path, options)
        results.put(("ok", start, time.time(), [float(r["energy"]["history"][-1]) for r in reports]))
    except BaseException:  # the parent reports it; a process that fails at the barrier frees the others
        barrier.abort()
        results.put(("error", traceback.format_exc()))


def split_row(method: str, clips: list, size: int, field_path, jobs: int, steps: int = 4) -> dict:
    """Clips per second and mean final energy of ``method`` over ``clips`` dealt into ``jobs`` processes."""
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(jobs), ctx.Queue()
    shares = [clips[k::jobs] for k in range(jobs)]
    procs = [ctx.Process(target=_share, args=(method, s, size, field_path, steps, barrier, results), daemon=True)
             for s in shares if s]
    for p in procs:
        p.start()
    try:
        outcomes = [results.get(timeout=WAIT_S) for _ in procs]
    finally:
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
    errors = [o[1] for o in outcomes if o[0] == "error"]
    if errors:
        raise RuntimeError(f"a {method} throughput process failed:\n{errors[0]}")
    seconds = max(o[2] for o in outcomes) - min(o[1] for o in outcomes)
    energies = [e for o in outcomes for e in o[3]]
    return {"throughput": method, "batch": size if method == "learned" else 1, "processes": len(procs),
            "clips": len(energies), "seconds": seconds, "clips_per_s": len(energies) / seconds,
            "energy": float(np.mean(energies))}
