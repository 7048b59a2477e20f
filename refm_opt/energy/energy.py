"""The motion energy as one CasADi Function, built once per (skeleton, T, editable, curvature joints, dt, eps).

Inputs ``Q`` (4J, T), ``R`` (3, T), ``Q0`` (4J, T), ``kappa0`` (1,) and
``weights`` (3,) = (init, smo, curv), so weights and targets change without
a rebuild. Outputs the total, each term and ``dE/dQ`` (4J, T). E_pen and
E_sem join as further terms (issues 4 and 6).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from refm_opt.energy.terms import init_term, kappa_term, smooth_term
from refm_opt.skeleton import Skeleton

TERM_NAMES = ("init", "smo", "curv")


@lru_cache(maxsize=16)
def build_energy(skeleton: Skeleton, T: int, editable: tuple[int, ...], curv_joints: tuple[int, ...],
                 dt: float = 1.0 / 60.0, eps: float = 1e-8) -> ca.Function:
    """``energy(Q, R, Q0, kappa0, weights) -> (E, E_init, E_smo, E_curv, kappa, grad_Q)``."""
    J = skeleton.num_joints
    Q, R, Q0 = ca.MX.sym("Q", 4 * J, T), ca.MX.sym("R", 3, T), ca.MX.sym("Q0", 4 * J, T)
    kappa0, w = ca.MX.sym("kappa0"), ca.MX.sym("weights", len(TERM_NAMES))
    e_init = init_term(J, T, editable)(Q, Q0)
    e_smo = smooth_term(J, T, editable)(Q)
    kappa = kappa_term(skeleton, T, curv_joints, dt, eps)(Q, R)
    e_curv = ca.fmax(0, kappa - kappa0)
    total = w[0] * e_init + w[1] * e_smo + w[2] * e_curv
    f = ca.Function(
        "energy", [Q, R, Q0, kappa0, w],
        [total, e_init, e_smo, e_curv, kappa, ca.gradient(total, Q)],
        ["Q", "R", "Q0", "kappa0", "weights"], ["E", "E_init", "E_smo", "E_curv", "kappa", "grad_Q"],
    )
    assert not f.has_free()
    return f
