"""Which frames of each leg the refinement may change: none while the source's foot is on the floor.

The initialisation puts the feet where they belong during the source's
contacts (``--init ik`` pins them); the direct solver's E_pen and E_sem
would move them again, and the foot skates. With the editable mask limited
to the limbs, a foot's place follows only from its own leg's rotations
(thigh, shin, foot, toe), so holding those at their initial values during
the side's contacts keeps the foot exactly where the initialisation put
it. ``leg_freedom`` gives (``LegFreedom.window``: per frame and joint) how
much of a step the solver takes there: 0 for a side's leg joints while any of the side's foot
joints (``FOOT_JOINTS``) is in contact on the source (``detect_contacts``),
rising by a smoothstep over ``blend_s`` on either side of each contact run,
1 elsewhere and for every other joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refm_opt.canonical import FOOT_JOINTS, SIDES
from refm_opt.kinematics import joint_positions
from refm_opt.rig import RigPair
from refm_opt.rig_measures import rest_leg_length
from refm_opt.retarget.contacts import ContactConfig, detect_contacts
from refm_opt.skeleton import Motion

LEG_JOINTS = ("UpLeg", "Leg", "Foot", "ToeBase")


def contact_weight(contact: np.ndarray, blend_frames: int) -> np.ndarray:
    """(T,) in [0, 1]: 1 on contact frames, falling by a smoothstep to 0 at ``blend_frames`` + 1 frames away."""
    T = contact.shape[0]
    on = np.flatnonzero(contact)
    if on.size == 0:
        return np.zeros(T)
    idx = np.arange(T)
    k = np.clip(np.searchsorted(on, idx), 1, on.size) - 1
    distance = np.minimum(np.abs(idx - on[k]), np.abs(idx - on[np.minimum(k + 1, on.size - 1)]))
    s = np.clip(1.0 - distance / (blend_frames + 1.0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True)
class LegFreedom:
    """The step fractions of a clip, compact: per side a (T,) weight and that side's leg joints.

    free : (T, S) in [0, 1], one column per side with a mapped leg; joints : the target joints of each side;
    num_joints : J of the target skeleton.
    """

    free: np.ndarray
    joints: tuple[tuple[int, ...], ...]
    num_joints: int

    def window(self, a: int, b: int) -> np.ndarray:
        """(b - a, J) step fractions of frames ``a:b`` (1 for every joint that is not a held leg)."""
        out = np.ones((b - a, self.num_joints))
        for column, joints in enumerate(self.joints):
            out[:, list(joints)] = self.free[a:b, column, None]
        return out

    def resampled(self, times: np.ndarray, fps: float) -> "LegFreedom":
        """The fractions at ``times`` (s), linear between this clip's frames at ``fps``."""
        t0 = np.arange(self.free.shape[0]) / fps
        free = np.stack([np.interp(times, t0, c) for c in self.free.T], axis=1) if self.joints else self.free[:0]
        return LegFreedom(free.reshape(len(times), len(self.joints)), self.joints, self.num_joints)

    def held_share(self) -> float:
        """The share of the leg frames with a fraction below 1."""
        return float((self.free < 1.0).mean()) if self.free.size else 0.0


def leg_freedom(pair: RigPair, source: Motion, config: ContactConfig | None = None) -> LegFreedom:
    """The step fractions over the target's joints for the source's frames ``source`` (module notes)."""
    config = config or ContactConfig()
    src, tgt = pair.source, pair.target
    T = source.num_frames
    sides = []
    for side in SIDES:
        feet = [src.mapping.rig_index(n) for n in FOOT_JOINTS if n.startswith(side) and src.mapping.rig_index(n) >= 0]
        legs = tuple(j for j in (tgt.mapping.rig_index(side + n) for n in LEG_JOINTS) if j >= 0)
        if feet and legs:
            sides.append((feet, legs))
    free = np.ones((T, len(sides)))
    if T and sides:
        feet = [j for f, _ in sides for j in f]
        pos = joint_positions(src.skeleton, source, feet)
        leg = rest_leg_length(src.skeleton, src.mapping)
        blend = max(1, int(round(config.blend_s * source.fps)))
        k = 0
        for column, (side_feet, _) in enumerate(sides):
            contact = np.any([detect_contacts(pos[:, k + i], source.fps, leg, config) for i in range(len(side_feet))],
                             axis=0)
            k += len(side_feet)
            free[:, column] = 1.0 - contact_weight(contact, blend)
    return LegFreedom(free, tuple(legs for _, legs in sides), tgt.skeleton.num_joints)
