"""Built-in joint-name tables: canonical (Mixamo) name -> names used by other schemes.

Names are compared after ``normalise_name``: namespace and ``mixamorigN``
prefixes removed, lower case, no separators. Left/right patterns are written
once with ``{s}`` (``Left``/``Right`` style), ``{l}`` (``l``/``r``) or
``{L}`` (``L``/``R``) and expanded for both sides.
"""

from __future__ import annotations

import re

from refm_opt.canonical import FINGERS, SIDES

_PREFIX = re.compile(r"^(mixamorig\d*|cc_base|ccbase|rl)[_:]?", re.IGNORECASE)


def normalise_name(name: str) -> str:
    """Comparable form of a joint name: ``'mixamorig1:LeftArm'`` -> ``'leftarm'``."""
    n = _PREFIX.sub("", re.split(r"[:|/]", name)[-1])
    return re.sub(r"[\s_\-.]", "", n).lower()


def _expand(table: dict[str, list[str]]) -> dict[str, list[str]]:
    """Expand side patterns into both sides."""
    out: dict[str, list[str]] = {}
    for canon, names in table.items():
        if "{s}" not in canon:
            out[canon] = names
            continue
        for side in SIDES:
            letter = side[0].lower()
            out[canon.replace("{s}", side)] = [
                n.replace("{s}", side).replace("{l}", letter).replace("{L}", letter.upper()) for n in names
            ]
    return out


def _fingers(pattern: str, numbers=(1, 2, 3, 4), names: dict[str, str] | None = None) -> dict[str, list[str]]:
    """Finger entries from a pattern with ``{f}`` (finger name) and ``{n}`` (1..4)."""
    names = names or {f: f.lower() for f in FINGERS}
    out = {}
    for f in FINGERS:
        for k, n in zip((1, 2, 3, 4), numbers):
            if n is None:
                continue
            out[f"{{s}}Hand{f}{k}"] = [pattern.replace("{f}", names[f]).replace("{n}", str(n))]
    return out


_CANONICAL_NAMES = [
    "Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End",
    "{s}Shoulder", "{s}Arm", "{s}ForeArm", "{s}Hand",
    "{s}UpLeg", "{s}Leg", "{s}Foot", "{s}ToeBase", "{s}Toe_End",
]

MIXAMO = _expand({n: [n] for n in _CANONICAL_NAMES} | {f"{{s}}Hand{f}{k}": [f"{{s}}Hand{f}{k}"] for f in FINGERS for k in (1, 2, 3, 4)})

UNREAL = _expand({
    "Hips": ["pelvis"], "Spine": ["spine_01"], "Spine1": ["spine_02"], "Spine2": ["spine_03"],
    "Neck": ["neck_01"], "Head": ["head"], "HeadTop_End": ["head_leaf", "head_end"],
    "{s}Shoulder": ["clavicle_{l}"], "{s}Arm": ["upperarm_{l}"], "{s}ForeArm": ["lowerarm_{l}"], "{s}Hand": ["hand_{l}"],
    "{s}UpLeg": ["thigh_{l}"], "{s}Leg": ["calf_{l}"], "{s}Foot": ["foot_{l}"], "{s}ToeBase": ["ball_{l}"],
    "{s}Toe_End": ["ball_leaf_{l}", "ball_end_{l}"],
} | _fingers("{f}_0{n}_{l}") | {f"{{s}}Hand{f}4": [f"{f.lower()}_04_leaf_{{l}}", f"{f.lower()}_04_{{l}}"] for f in FINGERS})

CMU31 = _expand({
    "Hips": ["Hips"], "Spine": ["LowerBack"], "Spine1": ["Spine"], "Spine2": ["Spine1"], "Neck": ["Neck"],
    "Head": ["Head"], "{s}Shoulder": ["{s}Shoulder"], "{s}Arm": ["{s}Arm"], "{s}ForeArm": ["{s}ForeArm"],
    "{s}Hand": ["{s}Hand"], "{s}HandThumb1": ["{L}Thumb"], "{s}HandIndex1": ["{s}HandIndex1"],
    "{s}UpLeg": ["{s}UpLeg"], "{s}Leg": ["{s}Leg"], "{s}Foot": ["{s}Foot"], "{s}ToeBase": ["{s}ToeBase"],
})

CMU_COLLAR = _expand({
    "Hips": ["Hips"], "Spine": ["lowerback"], "Spine1": ["Chest"], "Spine2": ["Chest2"], "Neck": ["lowerneck"],
    "Head": ["Head"], "{s}Shoulder": ["{s}Collar"], "{s}Arm": ["{s}Shoulder"], "{s}ForeArm": ["{s}Elbow"],
    "{s}Hand": ["{s}Wrist"], "{s}HandThumb1": ["{L}Thumb"],
    "{s}UpLeg": ["{s}Hip"], "{s}Leg": ["{s}Knee"], "{s}Foot": ["{s}Ankle"], "{s}ToeBase": ["{s}Toe"],
})

CC_BASE = _expand({
    # CC_Base_Hip is the root above both the pelvis (legs) and the waist
    # (spine); the pelvis bone is what carries the hips' skin and tilt.
    "Hips": ["Pelvis", "Hip"], "Spine": ["Waist"], "Spine1": ["Spine01"], "Spine2": ["Spine02"], "Neck": ["NeckTwist01"],
    "Head": ["Head"], "{s}Shoulder": ["{L}_Clavicle"], "{s}Arm": ["{L}_Upperarm"], "{s}ForeArm": ["{L}_Forearm"],
    "{s}Hand": ["{L}_Hand"], "{s}UpLeg": ["{L}_Thigh"], "{s}Leg": ["{L}_Calf"], "{s}Foot": ["{L}_Foot"],
    "{s}ToeBase": ["{L}_ToeBase"],
} | _fingers("{L}_{f}{n}", numbers=(1, 2, 3, None), names={f: ("Mid" if f == "Middle" else f) for f in FINGERS}))

MPFB2_DEFAULT = _expand({
    "Hips": ["root"], "Spine": ["spine05"], "Spine1": ["spine03"], "Spine2": ["spine01"], "Neck": ["neck01"],
    "Head": ["head"], "{s}Shoulder": ["clavicle.{L}"], "{s}Arm": ["upperarm01.{L}"], "{s}ForeArm": ["lowerarm01.{L}"],
    "{s}Hand": ["wrist.{L}"], "{s}UpLeg": ["upperleg01.{L}"], "{s}Leg": ["lowerleg01.{L}"], "{s}Foot": ["foot.{L}"],
    "{s}ToeBase": ["toe1-1.{L}"],
} | _fingers("finger{f}-{n}.{L}", numbers=(1, 2, 3, None),
             names={f: str(i + 1) for i, f in enumerate(FINGERS)}))

SCHEMES: dict[str, dict[str, list[str]]] = {
    "mixamo": MIXAMO,
    "unreal": UNREAL,
    "cmu31": CMU31,
    "cmu_collar": CMU_COLLAR,
    "cc_base": CC_BASE,
    "mpfb2": MPFB2_DEFAULT,
}
