"""Where the packaged semantic encoder lives (no torch import, so plugin loading stays light)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SHIPPED_NAME = "semantic_encoder"


def shipped_encoder_path() -> Path:
    """Path (without suffix) of the packaged encoder: ``learned/data/semantic_encoder.{safetensors,json}``."""
    return Path(str(resources.files("learned").joinpath("data", SHIPPED_NAME)))
