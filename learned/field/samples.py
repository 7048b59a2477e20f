"""The field's training samples: states along a short descent of the reference energy, with the direction
the direct solver steps along at each.

One sample set per (source clip, target character, initialisation): the clip is retargeted at
``SampleConfig.fps`` (copy or IK, no refinement), ``windows`` windows of ``window_frames`` frames are
drawn (seeded), and each window's energy is built exactly as ``--refine direct`` builds it
(``refine_direct.direct_problem``: E_pen, E_sem, contact hold, the default ``DirectConfig``). From
``m_0 = Pi(m_init)`` the descent takes ``states`` steps ``m_{i+1} = Pi(m_i + eta u_i)`` (the report's
eta = 0.05), where the target ``u_i`` is

- ``gradient`` (default): the direct solver's own direction, its provider (the time-smoothed negative
  gradient) made into a step direction by ``solver.step_direction`` (tangent, mask, contact hold,
  normalised as the solver normalises): the field imitates the baseline it is compared with;
- ``raw``: the report's ``Norm(P[-grad E])``, the unsmoothed projected gradient through the same steps;
- ``flow``: toward the optimum, ``Norm(P[m* - m_i])`` through the same steps, where ``m*`` is the window's
  capped converged solve (``solver.solve_converged`` with the direct solver's provider, ``flow_descent``
  descent steps then ``flow_lbfgs`` L-BFGS iterations; a full one costs tens of seconds per window).

Each state stores float16 tokens (``inputs.step_tokens``, (W, 22, 14)), the body joints' rotations
and target directions ((W, 22, 4) each, float32), the step index and the source embedding (the mean
of its window's E_sem targets); per set the editable body joints (22,) and the target condition (22, 7).
Sets are ``.npz`` files under the cache folder with a ``manifest.json`` that pins what they imitate
(the encoder digest, the energy and solver settings, the sample settings); a cache whose manifest
differs is refused, one that matches is resumed (sets already on disk are kept).
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from refm_opt.energy.config import ENERGY_REVISION
from refm_opt.energy.pen_terms import pen_term_for
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_bytes, atomic_write_text
from refm_opt.io.loaders import LoadedTarget, load_clip
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.progress import progress_bar
from refm_opt.refine_direct import DirectConfig, direct_problem, direction_provider, semantic_model, solve_freedom
from refm_opt.solver import StepContext, solve_converged, step_direction

from learned.field.inputs import step_tokens, target_descriptor
from learned.field.model import FieldConfig

TARGETS = ("gradient", "raw", "flow")


@dataclass(frozen=True)
class SampleConfig:
    """How samples are made (module notes)."""

    states: int = 4  # S
    eta: float = 0.05  # the descent's step between states
    window_frames: int = 64  # frames of a drawn window
    windows: int = 1  # windows drawn per pair (fewer where the clip is short)
    fps: float = 60.0  # the retargeting's rate (the direct solver's solve rate)
    target: str = "gradient"
    flow_descent: int = 20  # flow: the capped converged solve's descent steps
    flow_lbfgs: int = 30  # flow: and its L-BFGS iterations
    canonical: bool = True  # tokens turned to the window's first heading (``FieldConfig.canonical``)

    def __post_init__(self) -> None:
        if self.target not in TARGETS:
            raise InputError(f"unknown field target {self.target!r}; known: {', '.join(TARGETS)}")
        if self.windows < 1 or self.states < 1 or self.window_frames < 2:
            raise InputError(f"samples need windows >= 1, states >= 1 and window_frames >= 2, got {self.windows}, "
                             f"{self.states} and {self.window_frames}")


@dataclass(frozen=True)
class SamplePair:
    """One (source clip, target character, initialisation) of the set, and the seed of its window."""

    source: str
    target: str
    init: str
    seed: int

    @property
    def name(self) -> str:
        """The set's file stem: a digest of the pair."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


def manifest_for(config: SampleConfig, direct: DirectConfig, encoder: str | None) -> dict:
    """What a cache of samples pins: the sample settings, the energy and solver they imitate (their settings and
    ``ENERGY_REVISION``, the terms' definition), the encoder."""
    return {"sample": asdict(config), "direct": json.loads(json.dumps(asdict(direct), default=str)),
            "encoder": encoder, "energy_revision": ENERGY_REVISION}


def flow_optimum(problem, provider, config: SampleConfig) -> np.ndarray:
    """(T, J, 4) rotations of the capped converged solve of ``problem`` (the flow target's ``m*``)."""
    return solve_converged(problem, provider, config.flow_descent, config.flow_lbfgs).motion.rotations


def _target_direction(problem, rot, grad, provider, step: int, config: SampleConfig, normalise: str,
                      optimum: np.ndarray | None):
    if config.target == "flow":  # m* - m with m*'s quaternions on m's side (q and -q are one rotation)
        raw = optimum * np.where(np.sum(optimum * rot, axis=-1, keepdims=True) < 0, -1.0, 1.0) - rot
    elif config.target == "gradient":
        raw = provider(StepContext(step, rot, grad, problem.initial, problem.skeleton, problem.mapping,
                                   problem.editable_mask, problem.sem_target))
    else:
        raw = -grad
    return step_direction(problem, rot, raw, normalise)[0]


def pair_samples(pair: SamplePair, target: LoadedTarget, config: SampleConfig,
                 direct: DirectConfig = DirectConfig()) -> dict[str, np.ndarray] | None:
    """The sample set of ``pair`` (module notes), or None when no window has a non-zero first direction."""
    clip = load_clip(pair.source)
    result = retarget(clip, target, RetargetOptions(init=pair.init, fps=config.fps))
    rig_pair, motion = result.pair, result.motion
    T, W = motion.num_frames, min(config.window_frames, result.motion.num_frames)
    rng = np.random.default_rng(pair.seed)
    starts = sorted(int(a) for a in rng.choice(T - W + 1, size=min(config.windows, T - W + 1), replace=False))
    term = pen_term_for(target.character, rig_pair.target.mapping, direct.pen) if direct.energy.pen > 0 else None
    sem, _ = semantic_model(rig_pair, motion, direct.energy)
    freedom, _ = solve_freedom(rig_pair, motion, direct, motion.fps, T)
    descriptor = target_descriptor(target.character, rig_pair.target.mapping)
    joints = descriptor.joints
    states: dict[str, list] = {"tokens": [], "rotations": [], "targets": [], "steps": [], "embedding": []}
    editable = None
    for start in starts:
        window = motion.frames(start, start + W)
        source = None if sem is None else rig_pair.source.motion.frames(start, start + W)
        problem = direct_problem(rig_pair, window, direct, term, sem, source,
                                 None if freedom is None else freedom.window(start, start + W))
        provider = direction_provider(window, direct)
        embedding = (np.zeros(FieldConfig().embed_dim) if problem.sem_target is None
                     else np.asarray(problem.sem_target).mean(axis=1))
        editable = descriptor.direct & problem.editable_mask[joints]
        rot = problem.project(problem.rot0)
        optimum = flow_optimum(problem, provider, config) if config.target == "flow" else None
        for step in range(config.states):
            _, _, grad = (None, None, None) if config.target == "flow" else problem.evaluate(rot)
            d = _target_direction(problem, rot, grad, provider, step, config, direct.solver.normalise, optimum)
            if d is None:
                break
            states["tokens"].append(step_tokens(descriptor, problem.skeleton, rot, problem.rot0, window.root_translation,
                                                window.fps, problem.editable_mask, config.canonical).numpy().astype(np.float16))
            states["rotations"].append(rot[:, joints].astype(np.float32))
            states["targets"].append(d[:, joints].astype(np.float32))
            states["steps"].append(step)
            states["embedding"].append(embedding.astype(np.float32))
            rot = problem.project(rot + config.eta * d)
    if not states["tokens"]:
        return None
    return {**{k: np.stack(v) for k, v in states.items()}, "editable": editable,
            "condition": descriptor.condition.numpy()}


def check_manifest(cache: Path, manifest: dict) -> None:
    """Write ``manifest`` into a new cache, or check that the cache's is the same.

    Raises
    ------
    InputError when the cache was made for other settings, energy or encoder.
    """
    path = cache / "manifest.json"
    if path.is_file():
        known = json.loads(path.read_text())
        if known != manifest:
            differ = sorted(k for k in manifest if known.get(k) != manifest[k])
            raise InputError(f"the cache was made with other {', '.join(differ)}: use another folder", path)
        return
    cache.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(manifest, indent=2))


def build_samples(pairs: list[SamplePair], targets: dict[str, LoadedTarget], cache: Path, config: SampleConfig,
                  direct: DirectConfig = DirectConfig(), encoder: str | None = None, progress: bool = True) -> list[Path]:
    """The sample sets of ``pairs`` under ``cache`` (made where missing: resumable); their files, in order.

    ``targets``: loaded characters by the pairs' target paths (loaded once, their E_pen terms and Functions
    cached on them).
    """
    check_manifest(cache, manifest_for(config, direct, encoder))
    files = []
    bar = progress_bar(total=len(pairs), desc="field samples", unit="pair", disable=not progress)
    try:
        for pair in pairs:
            path = cache / f"{pair.name}.npz"
            if not path.is_file():
                arrays = pair_samples(pair, targets[pair.target], config, direct)
                if arrays is not None:
                    buffer = io.BytesIO()
                    np.savez(buffer, **arrays)
                    atomic_write_bytes(path, buffer.getvalue())
            if path.is_file():
                files.append(path)
            bar.update()
    finally:
        bar.close()
    return files
