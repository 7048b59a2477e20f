"""The Ray backend of ``refm batch`` (``pip install "refm[ray]"``): the items as tasks on Ray actors.

Each actor is one worker process with the local pool's per-worker caches
(``worker``: targets, E_pen terms, Functions), one CPU and one math thread.
Each actor holds at most ``IN_FLIGHT`` items; the actor whose item is done
gets the next one, so no item waits behind another actor's long one; rows
come back in completion order.

Without ``address`` the command starts a local Ray for its own use
(``num_cpus`` as ``--jobs``, no dashboard, an object store capped at
``OBJECT_STORE_BYTES``) and stops it at the end; with an address
(``ray://head:10001`` or ``auto``) it joins that cluster, whose machines
must all see the input and output paths (shared storage), see the README's
recipe.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

from refm_opt.batch.items import BatchItem
from refm_opt.batch.worker import BatchSettings, run_item, start_worker
from refm_opt.errors import InputError

IN_FLIGHT = 2
OBJECT_STORE_BYTES = 256 * 1024 * 1024


class BatchActor:
    """One Ray worker: pinned to one thread at start, then runs items with the worker's caches."""

    def __init__(self) -> None:
        start_worker(1)

    def run(self, item: BatchItem, folder: str, settings: BatchSettings, config_hash: str) -> dict:
        return run_item(item, Path(folder), settings, config_hash)


def _ray():
    try:
        import ray
    except ImportError as exc:
        raise InputError('--backend ray needs Ray: pip install "refm[ray]"') from exc
    return ray


def ray_rows(work: list[tuple[BatchItem, str]], folder: Path, settings: BatchSettings, jobs: int,
             address: str | None = None):
    """Rows of ``work`` (item, config hash) from ``jobs`` actors, in completion order (module notes)."""
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, object_store_memory=OBJECT_STORE_BYTES,
                     log_to_driver=False)
    try:
        if not work:
            return
        actor = ray.remote(num_cpus=1)(BatchActor)
        actors = [actor.remote() for _ in range(min(jobs, len(work)))]
        queue, pending = deque(work), {}  # result ref -> the actor running it

        def submit(k: int) -> None:
            item, h = queue.popleft()
            pending[actors[k].run.remote(item, str(folder), settings, h)] = k

        for _ in range(IN_FLIGHT):
            for k in range(len(actors)):
                if queue:
                    submit(k)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ready[0])
            if queue:
                submit(k)  # the actor that finished gets the next item: none waits behind a long one
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()
