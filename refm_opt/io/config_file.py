"""Configuration files (TOML): the retargeting settings of ``refm retarget --config`` (``refm_opt.config``)."""

from __future__ import annotations

from pathlib import Path

from refm_opt.config import RetargetConfig, retarget_config
from refm_opt.io.toml_file import read_toml


def read_retarget_config(path: str | Path) -> RetargetConfig:
    """The ``RetargetConfig`` of a TOML file; unknown keys and bad values are errors naming the file and the key."""
    path = Path(path)
    return retarget_config(read_toml(path, "config"), path)
