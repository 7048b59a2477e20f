"""A tiny untrained refinement field on disk, with the manifest a trained one carries (tests of its users)."""

import json
from dataclasses import asdict

import torch

from learned.checkpoint import save_model
from learned.field.model import FieldConfig, RefinementField
from learned.field.refine import load_field
from refm_opt.energy.config import ENERGY_REVISION, EnergyConfig

TINY = FieldConfig(blocks=1, hidden=16, heads=2, mlp=32)


def save_tiny_field(path, encoder: str | None, energy: EnergyConfig = EnergyConfig(),
                    revision: int = ENERGY_REVISION):
    """Write a seeded tiny field imitating ``energy`` of ``revision`` with ``encoder`` (a digest) at ``path``;
    returns ``path``."""
    torch.manual_seed(0)
    manifest = {"encoder": encoder, "direct": {"energy": json.loads(json.dumps(asdict(energy)))},
                "energy_revision": revision}
    save_model(path, RefinementField(TINY), {"samples": {"manifest": manifest}}, "field")
    load_field.cache_clear()
    return path
