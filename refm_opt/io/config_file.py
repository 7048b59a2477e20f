"""Configuration files (TOML): the energy weights of ``refm retarget --energy-config``."""

from __future__ import annotations

from pathlib import Path

from refm_opt.energy.config import EnergyConfig
from refm_opt.io.toml_file import read_toml


def read_energy_config(path: str | Path) -> EnergyConfig:
    """``[energy]`` (or the top-level keys) of a TOML file; unknown keys and bad values are errors naming the
    file and the key."""
    path = Path(path)
    data = read_toml(path, "config")
    return EnergyConfig.from_mapping(data.get("energy", data), path)
