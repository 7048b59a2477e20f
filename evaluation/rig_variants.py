"""Rig variants of a skinned character: the same body with another rest pose or other bone-local axes.

Production rigs differ from the presets mostly in their rests: arms a few
degrees below or above horizontal, A-poses, and bone-local frames in other
orientations. These builders make such rigs from any character, so the
copy's alignments can be measured on them (``evaluation.bench_align``):

- ``with_rest_arms(character, mapping, degrees)``: both upper arms' rest
  set to ``degrees`` below horizontal (negative: above), turned in the
  vertical plane of the arm; the bind mesh is the old one posed by its own
  skinning, so the body is the same, only bound in another pose. (The
  MPFB2 presets are bound with the arms about 48 degrees down.)
- ``with_rotated_frames(character, seed)``: every joint's local frame turned
  by a seeded random rotation; rest geometry, mesh and skinning unchanged.

``rig_variants`` gives the set measured: a T-pose, arms 10 and 20 degrees
below and 10 above horizontal, an A-pose (45 degrees down) and the
preset's own rest with rotated frames.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.rig_edits import with_arms_below_horizontal
from refm_opt.skeleton import Character
from refm_opt.skinning import skin_vertices

VARIANTS = {"t-pose": 0.0, "arms-10": 10.0, "arms-20": 20.0, "arms+10": -10.0, "a-pose": 45.0}  # below horizontal


def with_rest_arms(character: Character, mapping: RigMapping, degrees: float) -> Character:
    """``character`` bound with both upper arms (``LeftArm``, ``RightArm``) ``degrees`` below horizontal (module notes)."""
    sk = with_arms_below_horizontal(character.skeleton, mapping, degrees)
    new_pos, new_world = forward_kinematics(sk, sk.rest_rotations[None], sk.offsets[:1], None)
    vertices = skin_vertices(character, new_pos, new_world)[0]
    return replace(character, name=f"{character.name} arms {degrees:g} deg down", skeleton=sk, vertices=vertices)


def with_rotated_frames(character: Character, seed: int = 0) -> Character:
    """``character`` with every joint's local frame turned by a seeded random rotation (module notes)."""
    sk = character.skeleton
    rng = np.random.default_rng(seed)
    turns = quat.normalize(rng.normal(size=(sk.num_joints, 4)))  # R_j: new frame = old frame R_j
    parents = sk.parents
    rest = np.empty_like(sk.rest_rotations)
    offsets = sk.offsets.copy()
    for j in range(sk.num_joints):
        p = parents[j]
        if p < 0:
            rest[j] = quat.multiply(sk.rest_rotations[j], turns[j])
            continue
        # L'_j = conj(R_p) L_j R_j and o'_j = conj(R_p) o_j keep every rest world position and world axis W_j R_j.
        rest[j] = quat.multiply(quat.conjugate(turns[p]), quat.multiply(sk.rest_rotations[j], turns[j]))
        offsets[j] = quat.rotate(quat.conjugate(turns[p]), sk.offsets[j])
    return replace(character, name=f"{character.name} rotated frames", skeleton=replace(sk, rest_rotations=rest,
                                                                                      offsets=offsets))


def rig_variants(character: Character, mapping: RigMapping) -> dict[str, Character]:
    """Variant name -> the variant of ``character`` (``VARIANTS`` and ``rotated-frames``; module notes)."""
    out = {name: with_rest_arms(character, mapping, deg) for name, deg in VARIANTS.items()}
    out["rotated-frames"] = with_rotated_frames(character)
    return out
