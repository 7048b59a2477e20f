"""Child processes: one rule for when forking is safe, shared by every module that starts workers."""

from __future__ import annotations

import multiprocessing
import sys


def fork_available() -> bool:
    """True where child processes can be forked safely: Linux (macOS offers fork, but forking a process that
    has started system frameworks, as torch and BLAS do, can crash the child)."""
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def worker_context():
    """The multiprocessing context for short-lived workers: ``fork`` where ``fork_available``, else ``spawn``."""
    return multiprocessing.get_context("fork" if fork_available() else "spawn")
