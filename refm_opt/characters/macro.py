"""MakeHuman macro sliders -> weights of the MPFB2 macro shape targets.

Each slider (gender, age, muscle, weight, height, proportions) in [0, 1]
splits into its categories by linear interpolation inside the parts given by
``targets/macrodetails/macro.json`` (e.g. age 0 baby, 0.1875 child, 0.5
young, 1 old). A combined target (``universal-female-young-averagemuscle-
averageweight``) is weighted by the product of its categories' weights, as
MakeHuman does; race targets by race x gender x age.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

RACES = ("african", "asian", "caucasian")


@dataclass(frozen=True)
class MacroSliders:
    """MakeHuman macro slider values, each in [0, 1]; defaults are MakeHuman's neutral human."""

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    races: dict[str, float] = field(default_factory=lambda: {r: 1.0 / 3.0 for r in RACES})

    def __post_init__(self) -> None:
        for name in ("gender", "age", "muscle", "weight", "height", "proportions"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"slider {name} must be in [0, 1], got {v}")


def _category_weights(parts: list[dict], value: float) -> dict[str, float]:
    """Category name -> weight for one slider value; the empty name means 'no target'."""
    out: dict[str, float] = {}
    for part in parts:
        lo = min(max(round(part["lowest"], 4), 0.0), 1.0)
        hi = min(max(round(part["highest"], 4), 0.0), 1.0)
        if lo <= value <= hi and hi > lo:
            f = (value - lo) / (hi - lo)
            out[part["low"]] = out.get(part["low"], 0.0) + (1.0 - f)
            out[part["high"]] = out.get(part["high"], 0.0) + f
            break
    return {k: v for k, v in out.items() if k and v > 1e-9}


def target_weights(sliders: MacroSliders, macro_dir: Path) -> dict[str, float]:
    """Relative target path (under ``macro_dir``) -> weight, for the targets that exist on disk."""
    spec = json.loads((macro_dir / "macro.json").read_text(encoding="utf-8"))["macrotargets"]
    cat = {name: _category_weights(spec[name]["parts"], getattr(sliders, name))
           for name in ("gender", "age", "muscle", "weight", "height", "proportions")}
    out: dict[str, float] = {}

    def add(rel: str, w: float) -> None:
        if w > 1e-9 and (macro_dir / rel).is_file():
            out[rel] = out.get(rel, 0.0) + w

    for (g, wg), (a, wa) in itertools.product(cat["gender"].items(), cat["age"].items()):
        for race, wr in sliders.races.items():
            add(f"{race}-{g}-{a}.target.gz", wr * wg * wa)
        for (m, wm), (wt, ww) in itertools.product(cat["muscle"].items(), cat["weight"].items()):
            base = wg * wa * wm * ww
            add(f"universal-{g}-{a}-{m}-{wt}.target.gz", base)
            for h, wh in cat["height"].items():
                add(f"height/{g}-{a}-{m}-{wt}-{h}.target.gz", base * wh)
            for p, wp in cat["proportions"].items():
                add(f"proportions/{g}-{a}-{m}-{wt}-{p}.target.gz", base * wp)
    return out
