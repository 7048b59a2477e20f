"""Run a batch: skip what is done, run the rest on a backend, collect failures, write the summary.

``run_batch`` hashes every item (``fingerprint.item_hash``) and skips those
whose report already holds that hash, so a batch that is run again (after
Ctrl-C, a crash, or with a few items added) does only what is missing or
changed. The rest run on a backend:

- ``local`` (default): ``jobs`` worker processes (``worker.start_worker``
  pins each to one thread; with ``jobs=1`` the items run in this process
  and E_pen in its forked child, so one direct refinement uses both cores);
  at most two items per worker are in flight.
- ``ray`` (``refm_opt.batch.ray_backend``): the same items as tasks on Ray
  actors with the same per-worker caches.

Each result is a row (``worker.run_item``, with ``worker``: the host and
process id that ran it, and ``done_s``: seconds from the batch's start to the
row's arrival); rows are appended to ``DIR/batch.jsonl`` as they come (the
items of earlier runs stay there), a failed item's message goes to
``DIR/failures.csv``, and at the end ``summary.write_summary`` writes
``DIR/summary.csv`` and ``DIR/summary.md``. Ctrl-C stops the workers;
only complete items are on disk (each item's files are written together,
atomically).
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path

from refm_opt.batch.fingerprint import item_hash
from refm_opt.batch.items import BACKENDS, BatchItem
from refm_opt.batch.summary import write_failures, write_summary
from refm_opt.batch.worker import BatchSettings, run_item, start_worker
from refm_opt.errors import InputError
from refm_opt.processes import worker_context
from refm_opt.progress import progress_bar

log = logging.getLogger(__name__)
IN_FLIGHT = 2  # items submitted per worker ahead of the results taken


@dataclass(frozen=True)
class BatchResult:
    """What a batch did: rows of this run (one per item run), the items skipped as done, the wall time (s)."""

    rows: list[dict]
    skipped: int
    wall_s: float

    @property
    def failed(self) -> list[dict]:
        """The rows of the items that failed."""
        return [r for r in self.rows if not r["ok"]]


def _done(item: BatchItem, folder: Path, config_hash: str) -> bool:
    """True when ``item``'s report exists with ``config_hash`` (and its output beside it)."""
    path = item.report(folder)
    if not path.is_file():
        return False
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return (report.get("batch", {}).get("config_hash") == config_hash
            and Path(report.get("output", "")).is_file())


def _local_rows(work: list[tuple[BatchItem, str]], folder: Path, settings: BatchSettings, jobs: int):
    """Rows of ``work`` (item, hash) in completion order, in this process or ``jobs`` worker processes."""
    if jobs <= 1:
        for item, h in work:
            yield run_item(item, folder, settings, h)
        return
    with ProcessPoolExecutor(jobs, mp_context=worker_context(), initializer=start_worker, initargs=(1,)) as pool:
        pending: set = set()
        queue = deque(work)
        try:
            while queue or pending:
                while queue and len(pending) < IN_FLIGHT * jobs:
                    item, h = queue.popleft()
                    pending.add(pool.submit(run_item, item, folder, settings, h))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)  # no item waits behind a long one
                for future in done:
                    yield future.result()
        except BaseException:
            for future in pending:
                future.cancel()
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def run_batch(items: list[BatchItem], folder: str | Path, settings: BatchSettings | None = None,
              jobs: int = 1, backend: str = "local", address: str | None = None, progress: bool = True) -> BatchResult:
    """Run every item not yet done under ``folder`` (module notes); returns this run's rows."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    t0 = time.perf_counter()
    settings = settings or BatchSettings()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    # One worker alone runs E_pen in its own child process (both cores); several are one core each.
    settings = replace(settings, pen_worker=jobs == 1 and backend == "local")
    digests: dict[Path, str] = {}
    hashes = {item.name: item_hash(item, settings.hashed(), digests) for item in items}
    work = [(item, hashes[item.name]) for item in items if not _done(item, folder, hashes[item.name])]
    skipped = len(items) - len(work)
    if skipped:
        log.info("%d of %d items are done already (same config hash): skipped", skipped, len(items))
    rows: list[dict] = []
    bar = progress_bar(total=len(work), desc="batch", unit="item", disable=not progress)
    if backend == "ray":
        from refm_opt.batch.ray_backend import ray_rows

        results = ray_rows(work, folder, settings, jobs, address)
    else:
        results = _local_rows(work, folder, settings, jobs)
    try:
        with (folder / "batch.jsonl").open("a") as log_file:
            for row in results:
                row["done_s"] = time.perf_counter() - t0  # when the row came, from the batch's start
                rows.append(row)
                log_file.write(json.dumps(row) + "\n")
                log_file.flush()
                bar.set_postfix(failed=sum(not r["ok"] for r in rows))
                bar.update()
    finally:
        bar.close()
        write_failures(folder / "failures.csv", [r for r in rows if not r["ok"]])
    write_summary(folder, items, hashes)
    return BatchResult(rows, skipped, time.perf_counter() - t0)
