"""``--refine learned``: the direct refinement's loop with the trained field as its direction provider.

The same windows, solve rate, mask, contact hold, step set, K and accept/reject on the energy value as
``--refine direct`` (``refine_direct.refine_direct`` with ``provider_for``); the field replaces the
gradient, so no gradient is evaluated anywhere. The packaged field (``learned.shipped.shipped_field_path``)
is used only when what it was trained to imitate matches this run: the semantic encoder's digest and the
energy revision and weights in its samples' manifest must be today's (``check_field``); otherwise the refinement is
refused with the reason.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from functools import lru_cache
from pathlib import Path

from refm_opt.energy.config import ENERGY_REVISION
from refm_opt.errors import InputError
from refm_opt.plugins import registry
from refm_opt.refine_direct import DirectConfig, refine_direct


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


def refine_learned(pair, initial, options, field_path: Path | None = None):
    """``REFINERS``-style refinement (pair, initial target motion, options) -> (motion, report)."""
    from learned.field.inputs import target_descriptor
    from learned.field.provider import FieldDirection
    from learned.shipped import shipped_field_path

    path = Path(field_path) if field_path is not None else shipped_field_path()
    if not path.with_name(path.name + ".safetensors").is_file():
        raise InputError("no trained refinement field is installed: train one with refm train-field --install, "
                         "or use --refine direct", path)
    if pair.target.character is None:
        raise InputError("--refine learned needs a target with a skinned mesh", pair.target.path)
    field, meta = load_field(str(path))
    config = replace(options.config.refine, jobs=1)
    check_field(meta, config, path)
    descriptor = target_descriptor(pair.target.character, pair.target.mapping)
    providers = []

    def provider_for(window):
        providers.append(FieldDirection(field, descriptor))
        return providers[-1]

    motion, report = refine_direct(pair, initial, config, provider_for)
    report["energy"]["field"] = {"path": str(path), "forwards": sum(p.forwards for p in providers),
                                 "config": meta.get("field")}
    return motion, report
