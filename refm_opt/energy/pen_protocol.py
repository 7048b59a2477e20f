"""E_pen terms behind one interface: submit an evaluation, then collect its result.

The solver submits E_pen before it runs the CasADi Function (with E_sem)
and collects it afterwards. A term served by a child process
(``energy.term_worker.TermWorker``) evaluates meanwhile, so the two halves
share the cores; a term evaluated in the calling process
(``InlineEvaluation``, the synchronous default the vertex and sphere terms
use) evaluates when the result is collected. Either way the solver's code
path is the same, and the values are bit-identical.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

PenResult = tuple  # (value: float, gradient (T, J, 4) or None, extra: e.g. the correspondences (T, Q))


class PenTerm(Protocol):
    """An E_pen term of one character.

    Attributes
    ----------
    height : the character's height (m): E_pen is a depth as a fraction of it.
    seconds : accumulated evaluation time (s).
    neighbour_time_s : of which in correspondence search (0 where there is none).
    """

    height: float
    seconds: float
    neighbour_time_s: float

    def value_and_gradient(self, rotations: np.ndarray, root: np.ndarray, need_gradient: bool = True) -> PenResult:
        """E_pen, its gradient (T, J, 4) or None, and extra outputs at (T, J, 4) rotations and (T, 3) root."""

    def submit(self, rotations: np.ndarray, root: np.ndarray, need_gradient: bool = True) -> None:
        """Start an evaluation (one in flight at a time)."""

    def result(self) -> PenResult:
        """The submitted evaluation's ``value_and_gradient`` (waits for it)."""


class InlineEvaluation:
    """The synchronous ``submit``/``result`` of a term with ``value_and_gradient``: it evaluates at ``result``."""

    seconds: float = 0.0
    neighbour_time_s: float = 0.0
    _submitted: tuple | None = None

    def submit(self, rotations: np.ndarray, root: np.ndarray, need_gradient: bool = True) -> None:
        if self._submitted is not None:
            raise RuntimeError(f"{type(self).__name__}: collect the previous result first")
        self._submitted = (rotations, root, need_gradient)

    def result(self) -> PenResult:
        if self._submitted is None:
            raise RuntimeError(f"{type(self).__name__}: nothing submitted")
        args, self._submitted = self._submitted, None
        t0 = time.perf_counter()
        out = self.value_and_gradient(*args)
        self.seconds += time.perf_counter() - t0
        return out
