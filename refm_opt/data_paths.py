"""Where the shared data lives: ``--data``, else ``$REFM_DATA``, else ``../shared/data`` from the current folder."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from refm_opt.errors import InputError


def shared_data(arg: str | None = None) -> Path:
    """The shared data folder (holding ``cmu/``, ``mpfb2/``, ``characters/``); InputError if absent."""
    for cand in (arg, os.environ.get("REFM_DATA"), "../shared/data"):
        if cand and (Path(cand) / "cmu").is_dir():
            return Path(cand)
    raise InputError("shared data not found: pass --data DIR or set REFM_DATA")


def shared_clips(data: Path) -> list[Path]:
    """Every BVH clip of both CMU subsets, sorted."""
    return sorted((data / "cmu").glob("*/*.bvh"))


def spread(items: list, n: int | None) -> list:
    """``n`` items evenly spread over the list (all if ``n`` is None or at least its length)."""
    if n is None or n >= len(items):
        return items
    return [items[int(i)] for i in np.linspace(0, len(items) - 1, n)]


def ensure_character_files(data: Path, folder: Path, presets_only: bool = False) -> dict[str, Path]:
    """Name -> character file: the generated presets (written into ``folder`` where missing) and the Quaternius ones."""
    from refm_opt.characters.mpfb2 import PRESETS, preset_character
    from refm_opt.io.gltf_write import write_glb

    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in PRESETS:
        path = folder / f"{name}.glb"
        if not path.is_file():
            ch = preset_character(data / "mpfb2", name)
            write_glb(path, ch.skeleton, ch)
        out[name] = path
    if not presets_only:
        for path in sorted((data / "characters" / "quaternius").glob("*.gltf")):
            out[path.stem] = path
    return out
