"""One batch item in a worker that builds once and reuses: targets, their E_pen terms, the CasADi Functions.

A worker process keeps the targets it has loaded (``TARGETS_KEPT``, most
recent first). Everything built per target is cached on the loaded
objects: the E_pen term on the character (``energy.pen_terms``), the
energy and E_sem Functions on the skeleton, window length and frame rate
(``energy.functions``, ``learned.semantic``), so a batch with windows of
one length builds each target's Functions once. ``start_worker`` pins the
worker's math libraries to ``threads`` threads, so N workers use N cores.

``run_item`` retargets one item and writes its motion and report together
(all or nothing, ``io.atomic``); any error becomes a failed row with the
message, never a partial output.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

from refm_opt.batch.items import BatchItem
from refm_opt.config import RetargetConfig
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_all
from refm_opt.io.loaders import LoadedTarget, load_clip, load_target
from refm_opt.methods import method_options
from refm_opt.pipeline import motion_file_bytes, retarget
from refm_opt.skeleton import check_fps

log = logging.getLogger(__name__)
TARGETS_KEPT = 8


@dataclass(frozen=True)
class BatchSettings:
    """The batch-wide settings an item's result depends on (all in its config hash).

    format : ``auto`` (BVH for a BVH target, else GLB), ``glb``, ``bvh`` or ``fbx``.
    window : direct refinement window length in frames (every window of a clip that long or longer has it,
        so each target's Functions are built once); None keeps the default.
    metrics : ``none``, ``fast`` (no mesh metrics: Curv, foot skate, Sem_sim) or ``all`` (Pen as well).
    pen_worker : run E_pen in a child process of the worker (one worker per two cores).
    """

    format: str = "auto"
    window: int | None = None
    metrics: str = "all"
    pen_worker: bool = False

    def hashed(self) -> dict:
        """The settings that change an item's output (not how it is computed)."""
        return {"format": self.format, "window": self.window, "metrics": self.metrics}


_TARGETS: "OrderedDict[Path, LoadedTarget]" = OrderedDict()


def worker_id() -> str:
    """This process on this machine (``host:pid``; a Ray cluster's workers may share pids across machines)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def start_worker(threads: int = 1) -> None:
    """Pool initialiser: math libraries on ``threads`` threads (before torch and BLAS start work).

    torch is not imported here (2 s of a worker's start, for items that may never use it): one already
    imported (forked with the parent) is set now, a later import reads ``OMP_NUM_THREADS``.
    """
    os.environ["OMP_NUM_THREADS"] = str(threads)
    from threadpoolctl import threadpool_limits

    threadpool_limits(threads)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)


def _target(path: Path) -> LoadedTarget:
    """The loaded target of ``path``, kept for the next items that use it."""
    if path in _TARGETS:
        _TARGETS.move_to_end(path)
        return _TARGETS[path]
    target = load_target(path)
    _TARGETS[path] = target
    while len(_TARGETS) > TARGETS_KEPT:
        _TARGETS.popitem(last=False)
    return target


def item_options(item: BatchItem, settings: BatchSettings):
    """``RetargetOptions`` of an item: its method and manifest options on the batch settings."""
    options = dict(item.options)
    config = RetargetConfig()
    refine = config.refine
    if settings.window is not None:
        refine = replace(refine, window_frames=settings.window,
                         overlap_frames=min(refine.overlap_frames, max(0, settings.window // 4)))
    refine = replace(refine, pen=replace(refine.pen, worker=settings.pen_worker))
    config = replace(config, refine=refine).with_overrides(
        steps=int(options["steps"]) if "steps" in options else None, mask=options.get("mask"),
        solver=options.get("solver"))
    fps = check_fps(float(options["fps"]), where="manifest fps") if "fps" in options else None
    out = method_options(item.method, options.get("frames"), fps, config)
    if "align" in options:
        out = replace(out, align=options["align"])
    if "animation" in options:
        out = replace(out, animation=options["animation"])
    return out


def output_suffix(item: BatchItem, settings: BatchSettings) -> str:
    """The motion file's suffix of ``item``: the batch format, or BVH for a BVH target and GLB otherwise."""
    if settings.format != "auto":
        return f".{settings.format}"
    return ".bvh" if item.target.suffix.lower() == ".bvh" else ".glb"


def run_item(item: BatchItem, folder: Path, settings: BatchSettings, config_hash: str) -> dict:
    """Retarget ``item``, write its motion and report under ``folder``; the summary row (module notes)."""
    row = {"item": item.name, "source": str(item.source), "target": str(item.target), "method": item.method,
           "options": dict(item.options), "config_hash": config_hash, "ok": False, "worker": worker_id()}
    t0 = time.perf_counter()
    try:
        options = item_options(item, settings)
        target = _target(item.target)
        clip = load_clip(item.source, options.source_units, options.animation, bvh_positions=options.source_bvh_positions)
        metrics = settings.metrics != "none"
        result = retarget(clip, target, options, with_metrics=metrics, metrics=settings.metrics)
        output = item.output(folder, output_suffix(item, settings))
        t_write = time.perf_counter()
        files = {output: motion_file_bytes(output, target, result.motion)}
        report = dict(result.report)
        report["output"] = str(output)
        report["batch"] = {"item": item.name, "config_hash": config_hash, "settings": settings.hashed()}
        report["wall_time_s"] = time.perf_counter() - t0
        files[item.report(folder)] = json.dumps(report, indent=2).encode("utf-8")
        output.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_all(files)
        timings = report.get("timings_s", {})
        row.update(ok=True, output=str(output), frames=report.get("frames"), fps=report.get("fps"),
                   time_s=time.perf_counter() - t0, metrics_s=timings.get("metrics", 0.0),
                   pen_metric_s=(report.get("metrics_timings_s") or {}).get("pen", 0.0),
                   write_s=time.perf_counter() - t_write)
        final = (report.get("metrics") or {}).get("final") or {}
        row.update({k: final.get(k) for k in ("pen_limb", "pen_strict", "pen", "curv", "sem_sim", "foot_skate")})
    except InputError as exc:
        row.update(error=str(exc), time_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - one item's bug must not stop the batch; the trace goes to the log
        log.debug("item %s failed:\n%s", item.name, traceback.format_exc())
        row.update(error=f"{type(exc).__name__}: {exc}", time_s=time.perf_counter() - t0)
    return row
