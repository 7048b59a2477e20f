"""The characters a training set is retargeted onto: MPFB2 presets, random shape mixes, shipped characters."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from refm_opt.characters.macro import RACES, MacroSliders
from refm_opt.characters.mpfb2 import PRESETS, build_character, load_assets
from refm_opt.io.loaders import LoadedTarget, load_target


def random_sliders(rng: np.random.Generator) -> MacroSliders:
    """Macro sliders drawn uniformly (age from child up), races from a flat Dirichlet."""
    u = rng.uniform(size=6)
    races = rng.dirichlet(np.ones(len(RACES)))
    return MacroSliders(gender=u[0], age=0.1 + 0.9 * u[1], muscle=u[2], weight=u[3], height=u[4], proportions=u[5],
                        races=dict(zip(RACES, races.tolist())))


def character_pool(data: str | Path, random_count: int = 4, seed: int = 0, presets: bool = True,
                   shipped: bool = True) -> dict[str, LoadedTarget]:
    """Name -> target: the MPFB2 presets, ``random_count`` seeded random mixes, the Quaternius characters.

    ``data`` is the shared data folder (holding ``mpfb2/`` and ``characters/``).
    """
    data = Path(data)
    out: dict[str, LoadedTarget] = {}
    if presets or random_count:
        assets = load_assets(str((data / "mpfb2").resolve()))
        sliders = dict(PRESETS) if presets else {}
        rng = np.random.default_rng(seed)
        for i in range(random_count):
            sliders[f"random_{i:02d}"] = random_sliders(rng)
        for name, s in sliders.items():
            ch = build_character(assets, s, name)
            out[name] = LoadedTarget(Path(f"{name}.glb"), ch.skeleton, ch)
    if shipped:
        for path in sorted((data / "characters" / "quaternius").glob("*.gltf")):
            out[path.stem] = load_target(path)
    return out
