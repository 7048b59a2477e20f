"""Where the shared data lives: ``--data``, else ``$REFM_DATA``, else ``../shared/data`` from the current folder."""

from __future__ import annotations

import os
from pathlib import Path


def shared_data(arg: str | None = None) -> Path:
    """The shared data folder (holding ``cmu/``, ``mpfb2/``, ``characters/``); raises SystemExit if absent."""
    for cand in (arg, os.environ.get("REFM_DATA"), "../shared/data"):
        if cand and (Path(cand) / "cmu").is_dir():
            return Path(cand)
    raise SystemExit("shared data not found: pass --data DIR or set REFM_DATA")


def shared_clips(data: Path) -> list[Path]:
    """Every BVH clip of both CMU subsets, sorted."""
    return sorted((data / "cmu").glob("*/*.bvh"))
