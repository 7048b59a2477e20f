"""Where the packaged models live (no torch import, so plugin loading stays light)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SHIPPED_NAME = "semantic_encoder"
FIELD_NAME = "refinement_field"


def shipped_encoder_path() -> Path:
    """Path (without suffix) of the packaged encoder: ``learned/data/semantic_encoder.{safetensors,json}``."""
    return Path(str(resources.files("learned").joinpath("data", SHIPPED_NAME)))


def shipped_field_path() -> Path:
    """Path (without suffix) of the packaged refinement field: ``learned/data/refinement_field.{safetensors,json}``."""
    return Path(str(resources.files("learned").joinpath("data", FIELD_NAME)))
