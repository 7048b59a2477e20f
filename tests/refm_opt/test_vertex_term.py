"""E_pen (vertex formulation) in CasADi against its NumPy twin and central differences."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.energy.vertex_term import VertexPenetrationTerm
from refm_opt.energy.terms import clip_matrix
from capsules import arm_poses, body_with_arm


def test_value_matches_numpy_and_sees_penetration(capsules):
    ch, m, term = capsules
    rot, root = arm_poses(ch.skeleton, m, [0.0, 0.2, -0.2])
    pairs = term.correspondences(rot, root)
    f = term.function(3)
    value = float(f(clip_matrix(rot), root.T, *term.pair_inputs(pairs))[0])
    assert value == pytest.approx(term.value_numpy(rot, root, pairs), rel=1e-9)
    assert value > 0
    free = VertexPenetrationTerm(*body_with_arm(ch.skeleton, -0.05)[:2], n_query=60, n_reference=600)
    rot0, root0 = arm_poses(ch.skeleton, m, [0.0])
    assert free.value_numpy(rot0, root0) == 0.0


def test_gradient_matches_central_differences(capsules):
    ch, m, term = capsules
    rot, root = arm_poses(ch.skeleton, m, [0.0, 0.2, -0.2])
    pairs = term.correspondences(rot, root)
    grad = np.array(term.function(3)(clip_matrix(rot), root.T, *term.pair_inputs(pairs))[1])
    j = m.rig_index("LeftArm")
    h = 1e-6
    for t in range(3):
        for k in range(4):
            plus, minus = rot.copy(), rot.copy()
            plus[t, j, k] += h
            minus[t, j, k] -= h
            fd = (term.value_numpy(plus, root, pairs) - term.value_numpy(minus, root, pairs)) / (2 * h)
            assert grad[4 * j + k, t] == pytest.approx(fd, rel=1e-4, abs=1e-9)


def test_fast_value_and_gradient_match_the_symbolic_function(capsules):
    ch, m, term = capsules
    rot, root = arm_poses(ch.skeleton, m, [0.0, 0.2, -0.2])
    value, grad, pairs = term.value_and_gradient(rot, root)
    sym_value, sym_grad = term.function(3)(clip_matrix(rot), root.T, *term.pair_inputs(pairs))
    assert value == pytest.approx(float(sym_value), rel=1e-9)
    np.testing.assert_allclose(grad, np.array(sym_grad).T.reshape(grad.shape), rtol=1e-6, atol=1e-12)
    # The same search finds both pairs: the same value.
    assert term.value_numpy(rot, root, term.correspondences(rot, root)) == pytest.approx(value, rel=1e-9)


def test_sphere_term_value_gradient_and_rest_pose(demo_target, demo_clip):
    from refm_opt.energy.sphere_term import SpherePenetrationTerm
    from refm_opt.pipeline import RetargetOptions, retarget

    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:6"))
    term = SpherePenetrationTerm(demo_target.character, result.pair.target.mapping)
    s = term.spheres
    assert len(s.radii) > 40 and np.all(s.radii > 0) and len(term.pairs) > 100
    sk = demo_target.skeleton
    rest_rot = np.broadcast_to(sk.rest_rotations, (1, sk.num_joints, 4)).copy()
    assert term.value_numpy(rest_rot, sk.offsets[:1]) == 0.0  # pairs overlapping at rest are left out
    # Swing the left arm about the vertical through the chest: overlap appears and grows.
    m = result.pair.target.mapping
    arm = m.rig_index("LeftArm")
    axis = quat.rotate(quat.conjugate(sk.rest_world[1][sk.parents[arm]]), np.array([0.0, 1.0, 0.0]))
    rot = np.broadcast_to(sk.rest_rotations, (3, sk.num_joints, 4)).copy()
    for t, a in enumerate([0.0, -2.0, -3.0]):
        rot[t, arm] = quat.multiply(quat.from_axis_angle(axis, a), rot[t, arm])
    root = np.tile(sk.offsets[0], (3, 1))
    value, grad, active = term.value_and_gradient(rot, root)
    assert value == pytest.approx(term.value_numpy(rot, root), rel=1e-9)
    assert value > 0 and active[0].sum() == 0 and active[2].sum() > active[1].sum() > 0
    rng = np.random.default_rng(3)
    d = quat.tangent_project(rng.normal(size=rot.shape), rot) * 1e-6
    fd = (term.value_numpy(rot + d, root) - term.value_numpy(rot - d, root)) / 2
    assert np.sum(grad * d) == pytest.approx(fd, rel=1e-4, abs=1e-12)


def test_pairs_on_the_open_border_of_the_reference_surface_count_zero(demo_target, demo_clip):
    """The demo character's rest pose touches nothing, but its limbs' and head's nearest vertices on the rims
    left where the junction parts are cut away fail the normal test: E_pen is zero there only with the rule."""
    from refm_opt.pipeline import RetargetOptions, retarget

    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:6"))
    term = VertexPenetrationTerm(demo_target.character, result.pair.target.mapping, n_query=200, n_reference=2000)
    sk = demo_target.skeleton
    rest, root = np.broadcast_to(sk.rest_rotations, (1, sk.num_joints, 4)).copy(), sk.offsets[:1]
    pairs = term.correspondences(rest, root)
    counted = term.counted(pairs)
    assert np.all(term.border.sum(axis=1) > 0) and 0 < counted.mean() < 1
    np.testing.assert_array_equal(counted == 0, term.border[term.query_group, pairs])
    assert term.value_numpy(rest, root) == 0.0
    value, grad, _ = term.value_and_gradient(rest, root)
    assert value == 0.0 and not np.any(grad)
    term.border[:] = False  # the rule off: the rims' pairs penetrate
    assert term.value_numpy(rest, root) > 0
