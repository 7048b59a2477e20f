"""Child processes: one rule for when forking is safe, shared by every module that starts workers."""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time


def fork_available() -> bool:
    """True where child processes can be forked safely: Linux (macOS offers fork, but forking a process that
    has started system frameworks, as torch and BLAS do, can crash the child)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def worker_context():
    """The multiprocessing context for short-lived workers: ``fork`` where ``fork_available``, else ``spawn``."""
    return multiprocessing.get_context("fork" if fork_available() else "spawn")


def exit_with_parent(poll_s: float = 0.5) -> None:
    """In a worker process: end it (exit status 1) as soon as its parent is gone.

    A pool's workers outlive a parent that is killed without its clean-up (SIGTERM, SIGKILL, a crash) and
    would go on solving queued work for nobody; a daemon thread here watches the parent id.
    """
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="refm-exit-with-parent", daemon=True).start()
