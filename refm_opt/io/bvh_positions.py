"""BVH position channels: the two conventions in use, and the rule that picks one per file.

A joint's position channels (the root's, and any other joint's that has
them) are read in one of two ways:

- ``absolute``: the channel *is* the joint's local translation and the
  OFFSET is only the rest pose. Blender's exporter writes this (rest head as
  the root OFFSET, the position itself in the channels), Blender's importer
  reads it (pose location = channel - OFFSET, so the final position is the
  channel), and so do the Holden-style ``BVH.py`` readers of the
  motion-learning field (the channel replaces the offset).
- ``relative``: the channel is the displacement *from* the OFFSET (local
  translation = OFFSET + channel). iClone's exports use it (a 1.05 m root
  OFFSET and channels near zero height).

An axis without a position channel keeps its OFFSET in both. Where every
joint with position channels has a zero OFFSET the two agree.

``auto`` decides per file, on up to 600 frames spread evenly over the clip:

1. No joint with position channels has a non-zero OFFSET: both read the
   same; ``absolute`` is reported.
2. The root has position channels and a non-zero OFFSET: for each
   convention, score = |lowest height any joint reaches| + |median hips
   height - the OFFSET's height| (file units): a clip touches the floor
   (height 0) somewhere, and a character's hips spend the clip near their
   rest height, which is the root OFFSET in both conventions. Height is
   measured along the root OFFSET's largest axis (Y in iClone's and most
   files, Z in Blender's exports, which keep Blender's Z-up axes). The
   lower score wins; scores within 5% of the OFFSET's length of each other
   are a tie, and a tie reads ``absolute``. (The floor term is taken over
   the clip, not its first frames: clips that start on a box or a ladder
   exist.)
3. Only other joints are ambiguous: their channel values are compared with
   their OFFSETs (``absolute`` when the median channel is nearer the OFFSET
   than zero, summed over those joints; a tie reads ``absolute``).

The choice and its reason travel with the clip into reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refm_opt.kinematics import forward_kinematics
from refm_opt.skeleton import Skeleton

POSITION_CONVENTIONS = ("auto", "absolute", "relative")
_TIE_FRACTION = 0.05
_PROBE_FRAMES = 600


@dataclass(frozen=True)
class PositionChoice:
    """How a file's position channels were read.

    Attributes
    ----------
    convention : ``"absolute"`` or ``"relative"``.
    reason : one sentence: requested, or the rule of ``auto`` with its scores.
    """

    convention: str
    reason: str

    def report(self) -> dict:
        """JSON-ready ``{"convention", "reason"}``."""
        return {"convention": self.convention, "reason": self.reason}


def local_translations(offsets: np.ndarray, values: np.ndarray, joints: np.ndarray, has_channel: np.ndarray,
                       convention: str) -> np.ndarray:
    """Local translations of the joints with position channels under ``convention``.

    Parameters
    ----------
    offsets : (J, 3) float, the OFFSETs (file units).
    values : (T, P, 3) float, position channel values of the ``joints`` (P,) that have them (anything on an
        axis without a channel).
    has_channel : (J, 3) bool, which axes of which joints have a position channel.
    convention : ``"absolute"`` (channel replaces the offset) or ``"relative"`` (channel adds to it).

    Returns
    -------
    (T, P, 3) float, file units.
    """
    if convention not in ("absolute", "relative"):
        raise ValueError(f"position convention must be 'absolute' or 'relative', got {convention!r}")
    base = np.broadcast_to(offsets[joints], values.shape)
    moved = values if convention == "absolute" else base + values
    return np.where(has_channel[joints][None], moved, base)


def all_translations(offsets: np.ndarray, translations: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(T, J, 3): the OFFSETs, with the ``joints``' (P,) ``translations`` (T, P, 3) in place."""
    out = np.broadcast_to(offsets, (translations.shape[0],) + offsets.shape).copy()
    out[:, joints] = translations
    return out


def channel_values(translations: np.ndarray, offsets: np.ndarray, convention: str) -> np.ndarray:
    """Position channel values (T, J, 3) that ``local_translations`` reads back as ``translations`` (T, J, 3)."""
    if convention not in ("absolute", "relative"):
        raise ValueError(f"position convention must be 'absolute' or 'relative', got {convention!r}")
    return translations if convention == "absolute" else translations - offsets[None]


def _lowest_and_root_height(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
                            up: np.ndarray) -> tuple[float, float]:
    """The lowest height any joint reaches and the median root height over the frames given (along ``up`` (3,))."""
    pos, _ = forward_kinematics(skeleton, rotations, translations[:, 0], translations)
    height = pos @ up
    return float(height.min()), float(np.median(height[:, 0]))


def choose_convention(
    skeleton: Skeleton, rotations: np.ndarray, values: np.ndarray, joints: np.ndarray, has_channel: np.ndarray,
    requested: str = "auto",
) -> PositionChoice:
    """Pick the position convention of one file (see the module notes).

    Parameters
    ----------
    skeleton : the file's skeleton, offsets in file units.
    rotations : (T, J, 4) float local rotations. values, joints, has_channel : as ``local_translations``.
    requested : ``"auto"``, ``"absolute"`` or ``"relative"``.
    """
    if requested not in POSITION_CONVENTIONS:
        raise ValueError(f"BVH positions must be one of {', '.join(POSITION_CONVENTIONS)}, got {requested!r}")
    if requested != "auto":
        return PositionChoice(requested, f"{requested} as requested")
    offsets = skeleton.offsets
    scale = np.linalg.norm(offsets, axis=1).max(initial=0.0)
    ambiguous = has_channel.any(axis=1) & (np.abs(np.where(has_channel, offsets, 0.0)).max(axis=1) > 1e-9 * max(scale, 1.0))
    if not ambiguous.any():
        return PositionChoice("absolute", "no joint with position channels has a non-zero OFFSET: both conventions read the same")
    probe = np.unique(np.linspace(0, rotations.shape[0] - 1, _PROBE_FRAMES).round().astype(np.int64))
    rotations, values, n = rotations[probe], values[probe], probe.size
    local = lambda conv: all_translations(offsets, local_translations(offsets, values, joints, has_channel, conv), joints)  # noqa: E731
    if ambiguous[0]:
        axis = int(np.argmax(np.abs(offsets[0])))
        up = np.eye(3)[axis] * np.sign(offsets[0, axis])
        rest_height = float(offsets[0] @ up)
        scores = {}
        for conv in ("absolute", "relative"):
            low, root = _lowest_and_root_height(skeleton, rotations, local(conv), up)
            scores[conv] = abs(low) + abs(root - rest_height)
        tie = abs(scores["absolute"] - scores["relative"]) <= _TIE_FRACTION * float(np.linalg.norm(offsets[0]))
        pick = "absolute" if tie or scores["absolute"] <= scores["relative"] else "relative"
        detail = ", ".join(f"{k} {v:.4g}" for k, v in scores.items())
        why = "a tie reads absolute" if tie else f"{pick} puts the feet nearer the floor and the hips nearer their rest height"
        up_name = ("-" if up[axis] < 0 else "+") + "XYZ"[axis]
        return PositionChoice(pick, f"auto: root OFFSET is non-zero; over {n} frames the scores (|lowest joint height| "
                                    f"+ |median hips height - rest hips height|, file units, {up_name} up) are {detail}: {why}")
    med = all_translations(np.zeros_like(offsets), np.median(values, axis=0)[None], joints)[0]
    off = np.where(has_channel, offsets, 0.0)
    chan = np.where(has_channel, med, 0.0)
    to_offset = float(np.linalg.norm((chan - off)[ambiguous], axis=1).sum())
    to_zero = float(np.linalg.norm(chan[ambiguous], axis=1).sum())
    pick = "absolute" if to_offset <= to_zero else "relative"
    return PositionChoice(pick, f"auto: {int(ambiguous.sum())} non-root joints with position channels and non-zero OFFSETs; "
                                f"their channels lie {to_offset:.4g} from the OFFSETs and {to_zero:.4g} from zero "
                                f"(file units, median over {n} frames): {pick}")
