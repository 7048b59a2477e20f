"""``--refine learned``: the direct refinement's loop with the trained field as its direction provider.

The same windows, solve rate, mask, contact hold, step set, K and accept/reject on the energy value as
``--refine direct`` (``refine_direct.refine_direct`` with ``provider_for``); the field replaces the
gradient, so no gradient is evaluated anywhere. The packaged field (``learned.shipped.shipped_field_path``),
or the one ``refm retarget --field`` names, is used only when what it was trained to imitate matches this
run: the semantic encoder's digest and the energy revision and weights in its samples' manifest must be
today's (``check_field``); otherwise the refinement is refused with the reason.

``--refine learned+direct``: in each window the field's K steps, then K direct steps (the smoothed
gradient) from where they stopped, on the same energy (``then_direct``).

``refine_learned_batch`` (API): many clips refined in lockstep with one forward of the field per step
for all of them (``solver.solve_batch``); each clip is one window at its own rate.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from functools import lru_cache
from pathlib import Path

from refm_opt.energy.config import ENERGY_REVISION
from refm_opt.errors import InputError
from refm_opt.plugins import registry
from refm_opt.refine_direct import DirectConfig, clip_problem, direction_provider, refine_direct
from refm_opt.solver import SolveResult, solve, solve_batch


@lru_cache(maxsize=2)
def load_field(path: str):
    """The frozen field and its JSON at ``path`` (without suffix), loaded once."""
    from learned.checkpoint import load_model
    from learned.field.model import FieldConfig, RefinementField

    return load_model(path, "field", FieldConfig, RefinementField)


def check_field(meta: dict, config: DirectConfig, where: Path) -> None:
    """Refuse a field whose samples imitated another encoder, another energy revision (``ENERGY_REVISION``) or
    other energy weights than ``config``'s."""
    manifest = meta.get("samples", {}).get("manifest", {})
    encoder = registry().versions.get("semantic_encoder")
    if manifest.get("encoder") != encoder:
        raise InputError("the refinement field was trained with another semantic encoder: retrain it "
                         "(refm train-field --install)", where)
    if manifest.get("energy_revision") != ENERGY_REVISION:
        raise InputError(f"the refinement field imitates energy revision {manifest.get('energy_revision')}, this "
                         f"code's terms are revision {ENERGY_REVISION}: retrain it (refm train-field --install) or "
                         "use --refine direct", where)
    trained = manifest.get("direct", {}).get("energy")
    if trained != json.loads(json.dumps(asdict(config.energy))):
        raise InputError(f"the refinement field imitates the energy weights {trained}, this run uses "
                         f"{asdict(config.energy)}: retrain it or use --refine direct", where)


def then_direct(config: DirectConfig):
    """A ``refine_direct`` ``solve_fn``: the given provider's solve, then the direct solver's from its result."""

    def solve_both(problem, provider, solver_config) -> SolveResult:
        first = solve(problem, provider, solver_config)
        second = solve(problem, direction_provider(problem.initial, config), solver_config, first.motion.rotations)
        timings = {k: first.timings_s.get(k, 0) + second.timings_s.get(k, 0) for k in second.timings_s}
        return SolveResult(second.motion, first.energy_history + second.energy_history[1:],
                           first.term_history + second.term_history[1:], first.step_sizes + second.step_sizes,
                           f"learned: {first.stop_reason}; direct: {second.stop_reason}", timings)

    return solve_both


def _installed_field(pair, config: DirectConfig, field_path: str | Path | None):
    """(field, its JSON, path) of ``field_path`` (with or without suffix; default the packaged one), checked
    against ``config``."""
    from learned.checkpoint import checkpoint_files
    from learned.shipped import shipped_field_path

    weights, _ = checkpoint_files(shipped_field_path() if field_path is None else field_path)
    path = weights.with_suffix("")
    if not weights.is_file():
        if field_path is not None:
            raise InputError("no refinement field here: give refm train-field's DIR/field", weights)
        raise InputError("no trained refinement field is installed: train one with refm train-field --install, "
                         "or use --refine direct", path)
    if pair.target.character is None:
        raise InputError("--refine learned needs a target with a skinned mesh", pair.target.path)
    field, meta = load_field(str(path))
    check_field(meta, config, path)
    return field, meta, path


def refine_learned_batch(clips: list, options, field_path: str | Path | None = None) -> list[tuple]:
    """(motion, report) of each (pair, initial motion) of ``clips``, refined together (module notes).

    Raises
    ------
    InputError for a clip longer than a window (``DirectConfig.window_frames``) or above the solve rate:
    refine those one by one (``refine_learned``).
    """
    from learned.field.inputs import target_descriptor
    from learned.field.provider import batch_directions

    config = options.config.refine
    problems, descriptors, field = [], [], None
    by_rig: dict[tuple[int, int], object] = {}  # one descriptor per (character, mapping), however many clips
    for pair, initial in clips:
        if initial.num_frames > config.window_frames or initial.fps > config.solve_fps + 1e-9:
            raise InputError(f"a batched refinement takes clips of at most {config.window_frames} frames at "
                             f"{config.solve_fps:g} fps or less, got {initial.num_frames} at {initial.fps:g}",
                             pair.source.path)
        field, _, _ = _installed_field(pair, config, field_path)
        problems.append(clip_problem(pair, initial, config))
        key = (id(pair.target.character), id(pair.target.mapping))
        if key not in by_rig:
            by_rig[key] = target_descriptor(pair.target.character, pair.target.mapping)
        descriptors.append(by_rig[key])

    def directions(contexts: list) -> list:
        return batch_directions(field, [(descriptors[k], c) for k, c in contexts])

    directions.needs_gradient = False
    results = solve_batch(problems, directions, config.solver)
    return [(r.motion, {"energy": {"history": r.energy_history, "steps_accepted": r.steps_accepted,
                                   "stop_reason": r.stop_reason}}) for r in results]


def refine_learned(pair, initial, options, field_path: str | Path | None = None, with_direct: bool = False):
    """``REFINERS``-style refinement (pair, initial target motion, options) -> (motion, report); with
    ``with_direct`` the field's steps are followed by direct ones (module notes)."""
    from learned.field.inputs import target_descriptor
    from learned.field.provider import FieldDirection

    config = replace(options.config.refine, jobs=1)
    field, meta, path = _installed_field(pair, config, field_path)
    descriptor = target_descriptor(pair.target.character, pair.target.mapping)
    providers = []

    def provider_for(window):
        providers.append(FieldDirection(field, descriptor))
        return providers[-1]

    motion, report = refine_direct(pair, initial, config, provider_for, then_direct(config) if with_direct else solve)
    report["energy"]["field"] = {"path": str(path), "forwards": sum(p.forwards for p in providers),
                                 "config": meta.get("field")}
    return motion, report
