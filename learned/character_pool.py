"""The characters a training set is retargeted onto, and the body family held out from it.

- ``character_pool``: MPFB2 presets, random shape mixes, the Quaternius
  characters (the set the first encoder was trained on).
- ``training_bodies``: the presets and random mixes, the clips' own CMU
  skeletons, and ``variants`` bodies made from the presets and mixes by
  ``learned.body_variants`` (limbs +-25%, rest arms, joints missing).
- ``heldout_bodies``: the family no training body resembles: the Quaternius
  characters and ``count`` extreme variants (segments 30-40% longer or
  shorter) of the presets and the Quaternius characters, from their own seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from refm_opt.characters.macro import RACES, MacroSliders
from refm_opt.characters.mpfb2 import PRESETS, build_character, load_assets
from refm_opt.io.loaders import LoadedTarget, load_clip, load_target

from learned.body_variants import variant_pool

HELDOUT_SEED = 1000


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


def cmu_skeletons(clips: list[Path]) -> dict[str, LoadedTarget]:
    """The source skeleton of each clip folder (its first clip's), as skeleton-only targets ``cmu:<folder>``."""
    out: dict[str, LoadedTarget] = {}
    for path in sorted(clips):
        name = f"cmu:{path.parent.name}"
        if name not in out:
            out[name] = LoadedTarget(path, load_clip(path).skeleton)
    return out


def training_bodies(data: str | Path, clips: list[Path], random_count: int = 6, variants: int = 32,
                    seed: int = 0) -> dict[str, LoadedTarget]:
    """The encoder's training bodies (module notes); none of them is in ``heldout_bodies``."""
    bases = character_pool(data, random_count, seed, shipped=False)
    return {**bases, **cmu_skeletons(clips), **variant_pool(bases, variants, seed + 1)}


def heldout_bodies(data: str | Path, count: int = 12) -> dict[str, LoadedTarget]:
    """The held-out body family (module notes)."""
    presets = character_pool(data, 0, shipped=False)
    shipped = character_pool(data, 0, presets=False)
    extreme = variant_pool({**presets, **shipped}, count, HELDOUT_SEED, extreme=True, prefix="extreme")
    return {**shipped, **extreme}
