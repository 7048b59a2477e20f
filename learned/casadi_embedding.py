"""The frozen encoder inside CasADi: a ``casadi.Callback`` with a reverse derivative by torch autograd.

``EmbeddingCallback(Q (4J, T), R (3, T)) -> emb (D, W)``: window embeddings
of the rotations ``Q`` (the energy's layout, ``energy.terms.clip_matrix``)
and root ``R`` on one rig, computed in float32. Its reverse derivative
(``nadj == 1``) is a second Callback that takes the adjoint seed of ``emb``
and returns the vector-Jacobian products for ``Q`` and ``R``. Both read
their inputs and write their outputs through CasADi's buffer interface
(``eval_buffer``: the nonzeros in place, no DM conversion). The reverse reuses the
torch graph of a recent forward evaluation at the same inputs (CasADi calls
the forward and then the reverse on the same point when it evaluates a value
with its gradient, and the solver asks for the gradient at the line-search
candidate it accepted), and builds it otherwise.

Torch runs on one thread inside the Callback: a batch of one window is too
small to share, and a second torch thread spinning next to the thread pools
of the E_pen term's neighbour search made E_sem several times slower.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import casadi as ca
import numpy as np
import torch

from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Skeleton

from learned.features import rig_inputs


@contextmanager
def _one_thread():
    before = torch.get_num_threads()
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def _values(buffer, size: int) -> np.ndarray:
    """The float64 nonzeros of a buffer-interface input; CasADi passes None for an all-zero one."""
    return np.zeros(size) if buffer is None else np.frombuffer(buffer, dtype=np.float64)


def _write(buffer, values: torch.Tensor) -> None:
    """Write a result into a buffer-interface output (row-major ``values``), unless CasADi did not ask for it."""
    if buffer is not None:
        np.frombuffer(buffer, dtype=np.float64)[:] = values.detach().double().numpy().ravel()


GRAPHS_KEPT = 4  # the line search's three candidates and the current point


class EmbeddingCallback(ca.Callback):
    """See the module notes. ``sem`` is a ``learned.semantic.SemanticModel``."""

    def __init__(self, sem, skeleton: Skeleton, mapping: RigMapping, frames: int, fps: float):
        ca.Callback.__init__(self)
        self.sem, self.skeleton, self.fps = sem, skeleton, float(fps)
        self.J, self.T = skeleton.num_joints, int(frames)
        self.W, self.D = sem.num_windows(self.T, self.fps), sem.embed_dim
        self.joints, self.rest = rig_inputs(skeleton, mapping)
        self._graphs: dict = {}  # inputs key -> (q, r, emb), the last GRAPHS_KEPT forward evaluations
        self.keep_graphs = True  # False: forward evaluations build no autograd graph (no reverse will follow)
        self._reverse = None  # CasADi keeps only a weak reference: hold the reverse Callback here
        self.evaluations = {"forward": 0, "reverse": 0, "graph_reused": 0, "graph_built": 0}
        self.seconds = 0.0  # time spent in torch (forward and reverse), for benchmarks
        self.construct("sem_embedding", {"enable_fd": False})

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ("Q", "R")[i]

    def get_name_out(self, i: int) -> str:
        return "emb"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(4 * self.J, self.T) if i == 0 else ca.Sparsity.dense(3, self.T)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.D, self.W)

    def graph(self, q_values, r_values, keep: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Leaf tensors q (T, J, 4), r (T, 3) and embeddings (W, D) with their autograd graph at the inputs'
        nonzeros ``q_values`` (Q column-major: the (T, J, 4) rotations in C order) and ``r_values`` (likewise);
        with ``keep`` False (and no graph kept for these inputs) without autograd, and nothing is kept."""
        q_np = _values(q_values, self.T * self.J * 4)
        r_np = _values(r_values, self.T * 3)
        key = (q_np.tobytes(), r_np.tobytes())
        if key in self._graphs:
            self.evaluations["graph_reused"] += 1
            return self._graphs[key]
        q = torch.tensor(q_np.reshape(self.T, self.J, 4), dtype=torch.float32, requires_grad=keep)
        r = torch.tensor(r_np.reshape(self.T, 3), dtype=torch.float32, requires_grad=keep)
        with torch.set_grad_enabled(keep):
            emb = self.sem.embed_rotations(self.skeleton, self.joints, self.rest, q, r, self.fps)
        if not keep:
            return q, r, emb
        self.evaluations["graph_built"] += 1
        self._graphs[key] = (q, r, emb)
        while len(self._graphs) > GRAPHS_KEPT:
            self._graphs.pop(next(iter(self._graphs)))
        return q, r, emb

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg, res) -> int:
        """Embeddings (D, W) into ``res[0]`` from the nonzeros of Q and R (``arg``), in place (no DM)."""
        t0 = time.perf_counter()
        self.evaluations["forward"] += 1
        with _one_thread():
            _, _, emb = self.graph(arg[0], arg[1], self.keep_graphs)
        _write(res[0], emb)  # (W, D) row-major: (D, W) column-major
        self.seconds += time.perf_counter() - t0
        return 0

    def has_reverse(self, nadj: int) -> bool:
        return nadj == 1

    def get_reverse(self, nadj: int, name: str, inames, onames, opts):
        self._reverse = _EmbeddingReverse(self, name, opts)
        return self._reverse


class _EmbeddingReverse(ca.Callback):
    """``(Q, R, emb, adj_emb) -> (adj_Q, adj_R)`` of an ``EmbeddingCallback``."""

    def __init__(self, forward: EmbeddingCallback, name: str, opts: dict):
        ca.Callback.__init__(self)
        self.forward = forward
        self.construct(name, {**opts, "enable_fd": False})

    def get_n_in(self) -> int:
        return 4

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        f = self.forward
        return f.get_sparsity_in(i) if i < 2 else f.get_sparsity_out(0)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return self.forward.get_sparsity_in(i)

    def has_eval_buffer(self) -> bool:
        return True

    def eval_buffer(self, arg, res) -> int:
        """adj_Q and adj_R into ``res`` from Q, R, emb and the seed adj_emb (``arg``, nonzeros, column-major)."""
        t0 = time.perf_counter()
        f = self.forward
        f.evaluations["reverse"] += 1
        with _one_thread():
            q, r, emb = f.graph(arg[0], arg[1])
            seed = torch.tensor(_values(arg[3], f.W * f.D).reshape(f.W, f.D), dtype=torch.float32)
            gq, gr = torch.autograd.grad(emb, (q, r), seed, retain_graph=True)
        _write(res[0], gq)  # (T, J, 4) row-major: (4J, T) column-major
        _write(res[1], gr)
        f.seconds += time.perf_counter() - t0
        return 0
