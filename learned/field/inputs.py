"""What the refinement field sees at one solver step, as tensors over the 22 canonical body joints.

Per frame and body joint (``TOKEN_FEATURES`` = 14):

- the body's own motion features of the current motion (``learned.features.window_features``: pose
  relative to the hips, bone directions and root path, velocity; in leg lengths, turned to the first
  frame's heading; the encoder reads the standard body's instead), 9;
- the change from the initial motion, ``q * conj(q0)`` with w >= 0, 4;
- whether the solver may edit the joint (it is editable and the rig has it itself), 1.

Per body joint, the target condition (``CONDITION_FEATURES`` = 7): the rest condition of
``window_features`` (rest pose relative to the hips and bone length, in leg lengths, 4), the **shape
descriptor** of the skinned mesh (``TargetDescriptor``: the RMS distance of the vertices the joint's bone drives to its rest
position and the share of the mesh's vertices it drives, 2), and whether the rig lacks the joint (it
then reads its nearest mapped ancestor, 1). The source condition is the mean of the source's window
embeddings (E_sem's target); the step index is an integer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from refm_opt import quaternion as quat
from refm_opt.canonical import topology
from refm_opt.kinematics import forward_kinematics
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character, Skeleton

from learned.features import BODY_JOINTS, body_rig_joints, leg_length, window_features

TOKEN_FEATURES = 14
CONDITION_FEATURES = 7


@dataclass(frozen=True)
class TargetDescriptor:
    """The field's view of one target rig and mesh, computed once per character.

    joints : (22,) rig joint per body joint (a missing joint: its nearest mapped ancestor's).
    direct : (22,) bool, the rig has the body joint itself (only those receive the field's output).
    rest : (22, 3) rest positions of ``joints``, metres.
    shape : (22, 2) the shape descriptor (module notes).
    """

    joints: np.ndarray
    direct: np.ndarray
    rest: np.ndarray
    shape: np.ndarray

    @property
    def condition(self) -> torch.Tensor:
        """(22, 7) float32 target condition (module notes)."""
        rest = torch.as_tensor(self.rest, dtype=torch.float32)[None]
        _, cond = window_features(rest[:, None], rest, 1.0)
        extra = np.concatenate([self.shape, (~self.direct)[:, None]], axis=1)
        return torch.cat([cond[0], torch.as_tensor(extra, dtype=torch.float32)], dim=-1)


def target_descriptor(character: Character, mapping: RigMapping) -> TargetDescriptor:
    """The descriptor of a skinned character on its mapping (module notes)."""
    skeleton = character.skeleton
    joints = body_rig_joints(skeleton, mapping)
    canon = topology()
    direct = np.array([mapping.to_rig[canon.index[n]] >= 0 for n in BODY_JOINTS])
    rest_world = skeleton.rest_world[0]
    rest = rest_world[joints]
    leg = float(leg_length(torch.as_tensor(rest, dtype=torch.float64)[None])[0])
    dominant = character.skin_joints[np.arange(character.num_vertices), np.argmax(character.skin_weights, axis=1)]
    # Each vertex belongs to the body joint whose rig joint is its dominant joint or that joint's nearest
    # ancestor among the body joints' rig joints (fingers to the hand, twist bones to their limb).
    owner = np.full(skeleton.num_joints, -1)
    for b, j in enumerate(joints):
        if direct[b]:
            owner[j] = b
    for j in range(skeleton.num_joints):  # parents first
        if owner[j] < 0 and skeleton.parents[j] >= 0:
            owner[j] = owner[skeleton.parents[j]]
    vertex_owner = owner[dominant]
    shape = np.zeros((len(BODY_JOINTS), 2))
    for b in range(len(BODY_JOINTS)):
        mine = character.vertices[vertex_owner == b]
        if mine.size:
            shape[b] = (np.sqrt(np.mean(np.sum((mine - rest[b]) ** 2, axis=1))) / leg, mine.shape[0] / character.num_vertices)
    return TargetDescriptor(joints, direct, rest, shape)


def step_tokens(descriptor: TargetDescriptor, skeleton: Skeleton, rotations: np.ndarray, initial: np.ndarray,
                root: np.ndarray, fps: float, editable: np.ndarray, canonical: bool = True) -> torch.Tensor:
    """(T, 22, 14) float32 tokens of the current motion (module notes).

    rotations, initial : (T, J, 4) current and initial local rotations of the rig. root : (T, 3) metres.
    editable : (J,) bool, the joints the solver may change.
    canonical : motion features turned to the first frame's heading (False: the ablation without it).
    """
    pos, _ = forward_kinematics(skeleton, rotations, root)
    P = torch.as_tensor(pos[:, descriptor.joints], dtype=torch.float32)[None]
    rest = torch.as_tensor(descriptor.rest, dtype=torch.float32)[None]
    motion, _ = window_features(P, rest, fps, canonical)
    j = descriptor.joints
    change = quat.multiply(rotations[:, j], quat.conjugate(initial[:, j]))
    change = np.where(change[..., :1] < 0, -change, change)
    free = np.broadcast_to((descriptor.direct & editable[j])[None, :, None], change.shape[:2] + (1,))
    return torch.cat([motion[0], torch.as_tensor(np.concatenate([change, free], -1), dtype=torch.float32)], dim=-1)
