"""Energy configuration: the report's weights as defaults, E_sem's and E_pen's doubled (read from TOML by
``refm_opt.io.config_file``)."""

from __future__ import annotations

from dataclasses import dataclass, fields

from refm_opt.errors import InputError

# The definition of the energy's terms (not their weights), raised when one changes meaning: what was made to
# imitate an earlier revision (the refinement field's samples) is then refused. 2: E_pen counts no pair whose
# reference vertex lies on the open border of the group's reference surface, as the strict metric.
ENERGY_REVISION = 2


@dataclass(frozen=True)
class EnergyConfig:
    """Weights of ``E = w_sem E_sem + w_init E_init + w_pen E_pen + w_smo E_smo + w_curv E_curv``: the report's,
    but for ``sem`` and ``pen`` (measured, see below).

    ``dt`` is the time step of ``E_curv``'s acceleration (the report: 1/60 s),
    the same whatever the clip's frame rate: in natural units (``energy.problem``)
    E_curv is divided by the initial motion's kappa computed with the same ``dt``,
    so the scale cancels and only the relative increase counts. The Curv
    *metric* (``evaluation.motion_metrics.curvature``) uses the clip's own fps
    instead, because it reports a physical acceleration in m/s^2.
    ``eps`` (m^2/s^4) keeps the acceleration norm differentiable at zero. A
    weight of 0 switches a term off (E_sem is also off when no semantic
    encoder is installed; reports say so).
    """

    # The report's is 0.5 (``[refine.energy] sem = 0.5``). With the standard-body encoder, over the 64 shared clips x
    # 8 presets (ik -> ik+direct, evaluation.run_dataset), 0.5 lowers the mean Sem_sim by 0.0012 [-0.0025, -0.0000]
    # and 1.0 keeps it (+0.0001 [-0.0006, +0.0008]), for strict Pen -65.0% against -71.1% and limb Pen -13.7%
    # against -14.2%; Curv -0.1% against -0.2%. With the packaged encoder (L_out at T 0.05) 1.0 lowers it by 0.0013
    # [-0.0018, -0.0008] for strict Pen -74.3%; (sem, pen) = (8.0, 10.0) keeps it within noise (-0.0003 [-0.0006,
    # +0.0000]) for strict Pen -65.4%, short of the 70% goal, so the weights stay (README, the weight table).
    sem: float = 1.0
    init: float = 0.1
    # The report's is 2.0 (``[refine.energy] pen = 2.0``). Over the 64 shared clips x 8 presets (ik -> ik+direct,
    # evaluation.run_dataset) 4.0 lowers strict Pen by 75.1% against 69.3% with 2.0 and limb Pen by 14.5% against
    # 13.9%; Curv -0.3% against -0.4%, Sem_sim +0.4% against +0.5%, the same refinement time (measured with the
    # previous encoder and E_sem's weight 0.5).
    pen: float = 4.0
    smo: float = 0.1
    curv: float = 0.1
    dt: float = 1.0 / 60.0
    eps: float = 1e-8

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not value >= 0:
                raise InputError(f"{f.name} must be a non-negative number, got {value!r}")


PEN_FORMULATIONS = ("vertices", "spheres")


@dataclass(frozen=True)
class PenConfig:
    """How E_pen is evaluated (its weight is ``EnergyConfig.pen``; the terms: ``energy.pen_terms``)."""

    formulation: str = "vertices"  # "vertices" (the STaR vertex formulation, energy.vertex_term) or "spheres"
    # Vertex formulation: query samples (over all query groups), reference pool. Over the 64 shared clips x 8 presets
    # (ik -> ik+direct) 400 queries lower strict Pen by 69.3% against 63.7% with 200, limb Pen, Curv and Sem_sim the
    # same, for 5-15% more direct-refinement time (evaluation.bench_batch, alternating runs in two sittings).
    samples: tuple[int, int] = (400, 2000)
    worker: bool = True  # evaluate in a forked child process, overlapping the CasADi energy (energy.term_worker)
    rate: float = 10.0  # frames per second at which E_pen samples a clip

    def __post_init__(self) -> None:
        if self.formulation not in PEN_FORMULATIONS:
            raise InputError(f"unknown E_pen formulation {self.formulation!r}; known: {', '.join(PEN_FORMULATIONS)}")
        if not self.rate > 0:
            raise InputError(f"the E_pen rate must be positive, got {self.rate!r}")
        if len(self.samples) != 2 or min(self.samples) < 1:
            raise InputError(f"samples must be two positive counts (queries, reference pool), got {self.samples!r}")

    def stride(self, fps: float) -> int:
        """E_pen samples every ``stride``-th frame of a clip at ``fps``: ``round(fps / rate)``, at least 1."""
        return max(1, int(round(fps / self.rate)))
