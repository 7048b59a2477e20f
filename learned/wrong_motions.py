"""Wrong motions made from right ones: what the semantic encoder must tell apart from the source.

On body-position windows (T, 22, 3) of a ``TrainingSet``:

- ``mirrored``: mirrored in the x = 0 plane, left and right joints exchanged;
- ``frozen_arm``: one arm's forearm and hand fixed at their first-frame
  place relative to that side's shoulder joint (in world axes);
- ``shifted``: 0.5 s later (``SHIFT_S``): the window's second half and the
  next window's first half of the same clip on the same body.

``learned.heldout.motion_checks`` scores an encoder on them;
``hard_negatives`` adds them to training batches as negatives of every
anchor (``learned.train_encoder``), so an encoder does not get lenient as it
learns to ignore the body.
"""

from __future__ import annotations

import numpy as np

from learned.features import BODY_JOINTS, ENCODER_FPS
from learned.training_set import TrainingSet

SHIFT_S = 0.5
KINDS = ("mirrored", "frozen_arm", "shifted")
_MIRROR = np.array([BODY_JOINTS.index(n.replace("Left", "#").replace("Right", "Left").replace("#", "Right"))
                    for n in BODY_JOINTS])


def mirrored(P: np.ndarray) -> np.ndarray:
    """Body positions (..., 22, 3) mirrored in the x = 0 plane, left and right joints exchanged."""
    return (P * np.array([-1.0, 1.0, 1.0], dtype=P.dtype))[..., _MIRROR, :]


def frozen_arm(P: np.ndarray, side: str = "Right") -> np.ndarray:
    """Window positions (T, 22, 3) with ``side``'s forearm and hand fixed relative to its shoulder joint."""
    arm = BODY_JOINTS.index(f"{side}Arm")
    frozen = [BODY_JOINTS.index(f"{side}ForeArm"), BODY_JOINTS.index(f"{side}Hand")]
    out = P.copy()
    out[:, frozen] = P[:, arm:arm + 1] + (P[0, frozen] - P[0, arm])
    return out


def next_window_view(ts: TrainingSet, view: int) -> int | None:
    """The view of the same clip's next window on the same body and initialisation, or None (last window)."""
    ident = int(ts.identity[view])
    clip, window = ts.identities[ident].rsplit("#", 1)
    if ident + 1 >= len(ts.identities) or ts.identities[ident + 1] != f"{clip}#{int(window) + 1}":
        return None
    same = np.flatnonzero((ts.identity == ident + 1) & (ts.character == ts.character[view]) & (ts.init == ts.init[view]))
    return int(same[0]) if same.size else None


def shifted(ts: TrainingSet, view: int) -> np.ndarray | None:
    """The window of ``view`` 0.5 s later (module notes), or None where the clip has no next window."""
    nxt = next_window_view(ts, view)
    if nxt is None:
        return None
    shift = int(round(SHIFT_S * ENCODER_FPS))
    return np.concatenate([ts.positions[view][shift:], ts.positions[nxt][:shift]])


def hard_negatives(ts: TrainingSet, views: np.ndarray, count: int, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` wrong motions (n, T, 22, 3) and their rests (n, 22, 3) from random ``views``, kinds in turn."""
    positions, rests = [], []
    for k, v in enumerate(rng.choice(views, size=min(count, views.size), replace=False)):
        kind = KINDS[k % len(KINDS)]
        if kind == "mirrored":
            P, rest = mirrored(ts.positions[v]), mirrored(ts.rest[v])
        elif kind == "frozen_arm":
            P, rest = frozen_arm(ts.positions[v], ("Left", "Right")[k // len(KINDS) % 2]), ts.rest[v]
        else:
            P, rest = shifted(ts, v), ts.rest[v]
            if P is None:
                P = mirrored(ts.positions[v])
                rest = mirrored(ts.rest[v])
        positions.append(P)
        rests.append(rest)
    T = ts.positions.shape[1]
    if not positions:
        return np.zeros((0, T, len(BODY_JOINTS), 3), np.float32), np.zeros((0, len(BODY_JOINTS), 3), np.float32)
    return np.stack(positions).astype(np.float32), np.stack(rests).astype(np.float32)
