"""Other bodies for the encoder's training set: limbs scaled, arms lowered or raised, joints missing.

Production rigs differ from the MPFB2 presets in their proportions, their
rest poses and their joint sets. A ``BodyVariant`` describes one such body
relative to a base rig, and ``apply_variant`` builds it (skeleton only: the
training set needs no mesh):

- ``scales``: a factor per segment (``SEGMENTS``: torso, head, and per side
  the upper arm, forearm, hand, thigh, shin and foot), independent per
  segment and side. A rig joint's bone takes its canonical joint's segment;
  a joint the mapping does not know (twist bones, extras) takes the segment
  of the bones that leave its nearest mapped ancestor.
- ``arms_degrees``: both upper arms' rest this many degrees below horizontal
  (negative: above), or ``None`` to keep the base rig's rest.
- ``drop``: canonical joints removed from the rig (spine or neck joints,
  ``FINGERS`` for all fingers); children hang from the nearest kept joint.

``sample_variant`` draws one: training bodies scale each segment within
``TRAIN_SCALE`` (about +-25%); the held-out family's bodies
(``extreme=True``) lie beyond it, each segment 30-40% longer or shorter,
so no training body is like them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refm_opt.canonical import topology
from refm_opt.io.loaders import LoadedTarget
from refm_opt.mapping.rig_mapping import RigMapping, map_rig
from refm_opt.retarget.two_bone_ik import subtree
from refm_opt.rig_edits import with_arms_below_horizontal, with_bone_scales, without_joints

_SIDED = {"upper_arm": ("ForeArm",), "forearm": ("Hand",), "thigh": ("Leg",), "shin": ("Foot",),
          "foot": ("ToeBase", "Toe_End")}
SEGMENT_OF: dict[str, str] = {n: "torso" for n in ("Spine", "Spine1", "Spine2", "Neck", "LeftShoulder",
                                                    "RightShoulder", "LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg")}
SEGMENT_OF.update({"Head": "head", "HeadTop_End": "head"})
for _side in ("Left", "Right"):
    for _segment, _joints in _SIDED.items():
        SEGMENT_OF.update({f"{_side}{j}": f"{_side.lower()}_{_segment}" for j in _joints})
    SEGMENT_OF.update({n: f"{_side.lower()}_hand" for n, g in zip(topology().names, topology().groups)
                       if g == "finger" and n.startswith(_side)})
SEGMENTS = tuple(dict.fromkeys(SEGMENT_OF.values()))
FINGERS = "fingers"
DROPS = (("Spine1",), ("Spine2",), ("Neck",), ("Spine1", "Spine2"))
TRAIN_SCALE = (0.75, 1.25)
EXTREME_SCALE = (0.3, 0.4)  # |factor - 1| of the held-out family
ARMS_RANGE = (-15.0, 50.0)  # degrees below horizontal


@dataclass(frozen=True)
class BodyVariant:
    """One body relative to a base rig (module notes)."""

    scales: tuple[tuple[str, float], ...] = ()
    arms_degrees: float | None = None
    drop: tuple[str, ...] = ()

    def describe(self) -> str:
        """A short name: the largest scalings, the arm angle, what is dropped."""
        big = sorted(self.scales, key=lambda s: -abs(s[1] - 1.0))[:2]
        parts = [f"{s}x{f:.2f}" for s, f in big]
        if self.arms_degrees is not None:
            parts.append(f"arms{self.arms_degrees:+.0f}")
        parts.extend(f"no-{d}" for d in self.drop)
        return " ".join(parts) or "base"


def sample_variant(rng: np.random.Generator, extreme: bool = False) -> BodyVariant:
    """A random body: every segment scaled, half of them with other rest arms, some with joints missing."""
    if extreme:
        size = rng.uniform(*EXTREME_SCALE, size=len(SEGMENTS))
        factors = 1.0 + np.where(rng.uniform(size=len(SEGMENTS)) < 0.5, -size, size)
    else:
        factors = rng.uniform(*TRAIN_SCALE, size=len(SEGMENTS))
    arms = float(rng.uniform(*ARMS_RANGE)) if rng.uniform() < 0.5 else None
    drop: tuple[str, ...] = DROPS[rng.integers(len(DROPS))] if rng.uniform() < 0.3 else ()
    if rng.uniform() < 0.3:
        drop = drop + (FINGERS,)
    return BodyVariant(tuple(zip(SEGMENTS, np.round(factors, 4).tolist())), arms, drop)


def _segment_per_joint(mapping: RigMapping, parents: np.ndarray) -> list[str | None]:
    """The segment of each rig joint's bone (module notes); ``None`` for the root."""
    canon = topology()
    leaving: dict[int, str] = {}
    for c in range(1, len(canon)):
        leaving.setdefault(int(canon.parents[c]), SEGMENT_OF[canon.names[c]])
    rig_to_canon = {int(j): c for c, j in enumerate(mapping.to_rig) if j >= 0}
    out: list[str | None] = [None]
    for j in range(1, len(parents)):
        if j in rig_to_canon and canon.names[rig_to_canon[j]] in SEGMENT_OF:
            out.append(SEGMENT_OF[canon.names[rig_to_canon[j]]])
            continue
        a = int(parents[j])
        while a >= 0 and a not in rig_to_canon:
            a = int(parents[a])
        out.append(leaving.get(rig_to_canon[a], "torso") if a >= 0 else "torso")
    return out


def apply_variant(target: LoadedTarget, variant: BodyVariant, name: str) -> LoadedTarget:
    """The skeleton-only target ``name``: ``target``'s rig changed as ``variant`` says."""
    sk = target.skeleton
    mapping = map_rig(sk, source=target.path)
    if variant.arms_degrees is not None:
        sk = with_arms_below_horizontal(sk, mapping, variant.arms_degrees)
    factors = dict(variant.scales)
    segment = _segment_per_joint(mapping, sk.parents)
    sk = with_bone_scales(sk, np.array([1.0] + [factors.get(s, 1.0) for s in segment[1:]]))
    canon = topology()
    dropped: set[int] = set()
    for d in variant.drop:
        names = [n for n, g in zip(canon.names, canon.groups) if g == "finger"] if d == FINGERS else [d]
        for n in names:
            j = mapping.rig_index(n)
            if j >= 0:
                dropped.add(j)
                if d == FINGERS:  # the finger's end joints and extras go with it
                    dropped.update(int(k) for k in np.flatnonzero(subtree(sk, j)))
    if dropped:
        sk = without_joints(sk, dropped)
    return LoadedTarget(Path(f"{name}.bvh"), sk)


def variant_pool(bases: dict[str, LoadedTarget], count: int, seed: int, extreme: bool = False,
                 prefix: str = "body") -> dict[str, LoadedTarget]:
    """``count`` seeded variants, the bases taken in turn: name -> skeleton-only target."""
    rng = np.random.default_rng(seed)
    names = sorted(bases)
    out = {}
    for i in range(count):
        base = names[i % len(names)]
        name = f"{prefix}_{i:02d}_{base}"
        out[name] = apply_variant(bases[base], sample_variant(rng, extreme), name)
    return out
