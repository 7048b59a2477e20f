"""An E_pen term evaluated in a forked child process, so that it overlaps the CasADi energy and E_sem.

The solver's energy has two halves of similar cost per evaluation: the
CasADi Function (with the semantic encoder's torch forward and backward
inside it) and the E_pen term (skinning and a neighbour search in NumPy and
SciPy). Both are single-threaded; on two cores they can run at the same
time. Threads do not help: both halves are many short calls that hold the
GIL between them, and two threads made each half about twice as slow. A
process does: ``TermWorker.submit`` sends the rotations to the child, the
caller evaluates the CasADi half meanwhile, and ``TermWorker.result``
collects E_pen. Results are bit-identical to the term's own
``value_and_gradient`` (the child runs that very code on a copy of the term).

The child is forked (it inherits the built term, so it starts at once),
ignores Ctrl-C (the parent handles it and the child ends when the pipe
closes), and is a daemon, so it never outlives the parent. Where forking
is not safe (``fork_available``: anything but Linux), ``worker_for`` returns
None and the solver evaluates the term in the calling process.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
import weakref

import numpy as np
from threadpoolctl import threadpool_limits

from refm_opt.processes import fork_available


def _serve(term, conn) -> None:
    """Child loop: ``(rotations, root, need_gradient)`` in, ``("ok", result, seconds, neighbour_seconds)`` out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threadpool_limits(1)  # one core for the child, the other for the parent: no spinning BLAS threads between them
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        rotations, root, need_gradient = message
        t0 = time.perf_counter()
        n0 = getattr(term, "neighbour_time_s", 0.0)
        try:
            result = term.value_and_gradient(rotations, root, need_gradient)
        except Exception as exc:  # report it to the parent, which raises it
            conn.send(("error", f"{type(exc).__name__}: {exc}", 0.0, 0.0))
            continue
        conn.send(("ok", result, time.perf_counter() - t0, getattr(term, "neighbour_time_s", 0.0) - n0))


def _close(state: dict) -> None:
    """Stop the child in ``state`` ({"conn", "process"}), if any."""
    conn, process = state.pop("conn", None), state.pop("process", None)
    if conn is None:
        return
    try:
        conn.send(None)
        conn.close()
    except (OSError, ValueError):
        pass
    process.join(timeout=1.0)
    if process.is_alive():
        process.terminate()


class TermWorker:
    """A penetration term served by a forked child (see module notes); one request in flight at a time.

    The child is forked at the first request and again after ``close``, so a closed worker still works.

    Parameters
    ----------
    term : an E_pen term with ``value_and_gradient(rotations (T, J, 4), root (T, 3), need_gradient)``
        returning ``(value, gradient (T, J, 4) or None, extra)``.
    """

    def __init__(self, term):
        self.term = term
        self._state: dict = {}  # "conn", "process" while the child runs
        self._pending = False
        self.seconds = 0.0  # time the child spent evaluating
        self.neighbour_time_s = 0.0  # of which in the neighbour search (vertex formulation)
        self._finalizer = weakref.finalize(self, _close, self._state)

    def _start(self) -> None:
        ctx = multiprocessing.get_context("fork")
        conn, child = ctx.Pipe()
        process = ctx.Process(target=_serve, args=(self.term, child), daemon=True, name="refm-pen-term")
        process.start()
        child.close()
        self._state.update(conn=conn, process=process)

    @property
    def running(self) -> bool:
        """Whether the child process is alive."""
        return "process" in self._state and self._state["process"].is_alive()

    @property
    def height(self) -> float:
        return self.term.height

    def submit(self, rotations: np.ndarray, root: np.ndarray, need_gradient: bool = True) -> None:
        """Start evaluating E_pen at (T, J, 4) rotations and (T, 3) root in the child."""
        if self._pending:
            raise RuntimeError("TermWorker: collect the previous result first")
        if "conn" not in self._state:
            self._start()
        self._state["conn"].send((np.ascontiguousarray(rotations), np.ascontiguousarray(root), bool(need_gradient)))
        self._pending = True

    def result(self):
        """``(value, gradient or None, extra)`` of the submitted evaluation (waits for it)."""
        if not self._pending:
            raise RuntimeError("TermWorker: nothing submitted")
        try:
            status, payload, seconds, neighbours = self._state["conn"].recv()
        except EOFError as exc:
            raise RuntimeError("the E_pen worker process ended unexpectedly") from exc
        finally:
            self._pending = False
        if status != "ok":
            raise RuntimeError(f"E_pen worker: {payload}")
        self.seconds += seconds
        self.neighbour_time_s += neighbours
        return payload

    def value_and_gradient(self, rotations: np.ndarray, root: np.ndarray, need_gradient: bool = True):
        """The term's ``value_and_gradient``, evaluated in the child."""
        self.submit(rotations, root, need_gradient)
        return self.result()

    def close(self) -> None:
        """Stop the child now (it also stops with this object or the parent; a later request starts a new one)."""
        if self._pending:
            self.result()
        _close(self._state)


def worker_for(term):
    """A ``TermWorker`` serving ``term``, or None where processes cannot be forked."""
    return TermWorker(term) if term is not None and fork_available() else None
