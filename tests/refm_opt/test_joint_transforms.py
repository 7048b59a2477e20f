"""Rest-to-posed joint transforms: one (T, J, 12) layout, CasADi and NumPy twins equal; the pullback is exact."""

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.energy.joint_transforms import JointTransformMap, apply_columns, point_gradient
from refm_opt.kinematics import forward_kinematics
from refm_opt.skinning import joint_transforms


def _poses(skeleton, rng, T=3):
    rot = quat.normalize(np.broadcast_to(skeleton.rest_rotations, (T, skeleton.num_joints, 4))
                         + 0.2 * rng.normal(size=(T, skeleton.num_joints, 4)))
    return rot, skeleton.offsets[0] + 0.1 * rng.normal(size=(T, 3))


def test_casadi_and_numpy_transforms_are_equal_and_move_rest_points_with_their_joint(demo_target, rng):
    sk = demo_target.skeleton
    rot, root = _poses(sk, rng)
    A = JointTransformMap(sk).transforms(rot, root)
    pos, world = forward_kinematics(sk, rot, root)
    np.testing.assert_allclose(joint_transforms(sk, pos, world), A, atol=1e-10)
    # a point at a joint's rest position goes to its posed position; one along a bone turns with the joint
    rest_pos, rest_rot = sk.rest_world
    np.testing.assert_allclose(apply_columns(A, np.broadcast_to(rest_pos, A.shape[:2] + (3,))) + A[..., 9:], pos,
                               atol=1e-10)
    step = np.array([0.1, 0.0, 0.0])
    moved = apply_columns(A, np.broadcast_to(rest_pos + step, A.shape[:2] + (3,))) + A[..., 9:] - pos
    expected = quat.rotate(quat.multiply(world, quat.conjugate(rest_rot)[None]), np.broadcast_to(step, pos.shape))
    np.testing.assert_allclose(moved, expected, atol=1e-10)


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
