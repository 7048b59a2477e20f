"""Rest-to-posed joint transforms: equal to NumPy skinning's joint deltas; the pullback is the exact gradient."""

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.energy.joint_transforms import JointTransformMap, apply_columns, point_gradient
from refm_opt.kinematics import forward_kinematics
from refm_opt.skinning import joint_deltas


def _poses(skeleton, rng, T=3):
    rot = quat.normalize(np.broadcast_to(skeleton.rest_rotations, (T, skeleton.num_joints, 4))
                         + 0.2 * rng.normal(size=(T, skeleton.num_joints, 4)))
    return rot, skeleton.offsets[0] + 0.1 * rng.normal(size=(T, 3))


def test_transforms_equal_the_joint_deltas_of_forward_kinematics(demo_target, rng):
    ch = demo_target.character
    rot, root = _poses(ch.skeleton, rng)
    A = JointTransformMap(ch.skeleton).transforms(rot, root)
    pos, world = forward_kinematics(ch.skeleton, rot, root)
    R, t = joint_deltas(ch, pos, world)
    v = rng.normal(size=(3, ch.skeleton.num_joints, 3))
    np.testing.assert_allclose(apply_columns(A, v) + A[..., 9:], np.einsum("tjab,tjb->tja", R, v) + t, atol=1e-10)


def test_pullback_matches_central_differences(demo_target, rng):
    sk = demo_target.skeleton
    rot, root = _poses(sk, rng, T=2)
    fk = JointTransformMap(sk)
    v, g = rng.normal(size=(2, sk.num_joints, 3)), rng.normal(size=(2, sk.num_joints, 3))

    def energy(r):  # sum of g . (R v + t) over joints and frames
        A = fk.transforms(r, root)
        return float(np.sum(g * (apply_columns(A, v) + A[..., 9:])))

    grad = fk.pullback(rot, root, point_gradient(g, v))
    j, t = sk.num_joints // 2, 1
    for c in range(4):
        d = np.zeros_like(rot)
        d[t, j, c] = 1e-6
        numeric = (energy(rot + d) - energy(rot - d)) / 2e-6
        assert abs(numeric - grad[t, j, c]) < 1e-5 * max(1.0, abs(numeric))
