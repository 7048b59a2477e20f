"""The motion energy as one CasADi Function, built once per (skeleton, T, editable, curvature joints, dt, eps, E_sem).

Inputs ``Q`` (4J, T), ``R`` (3, T), ``Q0`` (4J, T), ``kappa0`` (1,) and
``weights`` (3,) = (init, smo, curv), so weights and targets change without
a rebuild. Outputs the total, each term and ``dE/dQ`` (4J, T). E_pen joins
outside (``solver.EnergyProblem``: its correspondences change per state).

With a ``semantic`` embedding Function ``(Q, R) -> emb (D, W)`` (the frozen
encoder's window embeddings, ``learned.casadi_embedding``), ``weights`` is
(init, smo, curv, sem), a further input ``sem_target`` (D, W) holds the
source's window embeddings and a further output ``E_sem`` is
``1 - mean_w <emb_w, target_w>`` (1 - Sem_sim).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from refm_opt.energy.terms import init_term, kappa_term, smooth_term
from refm_opt.skeleton import Skeleton

TERM_NAMES = ("init", "smo", "curv")


def _graph(skeleton: Skeleton, T: int, editable: tuple[int, ...], curv_joints: tuple[int, ...], dt: float, eps: float,
           semantic: ca.Function | None):
    """Symbolic inputs, their names, the total and the term outputs with their names."""
    J = skeleton.num_joints
    Q, R, Q0 = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("R", 3, T), ca.MX.sym("Q0", 4 * J, T)
    kappa0 = ca.MX.sym("kappa0")
    w = ca.MX.sym("weights", len(TERM_NAMES) + (semantic is not None))
    e_init = init_term(J, T, editable)(Q, Q0)
    e_smo = smooth_term(J, T, editable)(Q)
    kappa = kappa_term(skeleton, T, curv_joints, dt, eps)(Q, R)
    e_curv = ca.fmax(0, kappa - kappa0)
    total = w[0] * e_init + w[1] * e_smo + w[2] * e_curv
    inputs, in_names = [Q, R, Q0, kappa0, w], ["Q", "R", "Q0", "kappa0", "weights"]
    terms, term_names = [e_init, e_smo, e_curv, kappa], ["E_init", "E_smo", "E_curv", "kappa"]
    if semantic is not None:
        target = ca.MX.sym("sem_target", semantic.size1_out(0), semantic.size2_out(0))
        e_sem = 1 - ca.sum1(ca.sum2(semantic(Q, R) * target)) / semantic.size2_out(0)
        total = total + w[3] * e_sem
        inputs.append(target)
        in_names.append("sem_target")
        terms.append(e_sem)
        term_names.append("E_sem")
    return inputs, in_names, total, terms, term_names


@lru_cache(maxsize=16)
def build_energy(skeleton: Skeleton, T: int, editable: tuple[int, ...], curv_joints: tuple[int, ...],
                 dt: float = 1.0 / 60.0, eps: float = 1e-8, semantic: ca.Function | None = None) -> ca.Function:
    """``energy(Q, R, Q0, kappa0, weights[, sem_target]) -> (E, E_init, E_smo, E_curv, kappa, grad_Q[, E_sem])``."""
    inputs, in_names, total, terms, term_names = _graph(skeleton, T, editable, curv_joints, dt, eps, semantic)
    outputs = [total] + terms[:4] + [ca.gradient(total, inputs[0])] + terms[4:]
    names = ["E"] + term_names[:4] + ["grad_Q"] + term_names[4:]
    f = ca.Function("energy", inputs, outputs, in_names, names)
    assert not f.has_free()
    return f


@lru_cache(maxsize=16)
def build_energy_value(skeleton: Skeleton, T: int, editable: tuple[int, ...], curv_joints: tuple[int, ...],
                       dt: float = 1.0 / 60.0, eps: float = 1e-8, semantic: ca.Function | None = None) -> ca.Function:
    """``build_energy`` without the gradient (line-search candidates): ``(E, E_init, E_smo, E_curv, kappa[, E_sem])``."""
    inputs, in_names, total, terms, term_names = _graph(skeleton, T, editable, curv_joints, dt, eps, semantic)
    f = ca.Function("energy_value", inputs, [total] + terms, in_names, ["E"] + term_names)
    assert not f.has_free()
    return f
