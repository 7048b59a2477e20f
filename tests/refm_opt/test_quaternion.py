import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from refm_opt import quaternion as quat


def random_quats(rng, n):
    return quat.normalize(rng.normal(size=(n, 4)))


def test_multiply_matches_matrix_product(rng):
    a, b = random_quats(rng, 50), random_quats(rng, 50)
    np.testing.assert_allclose(quat.to_matrix(quat.multiply(a, b)), quat.to_matrix(a) @ quat.to_matrix(b), atol=1e-12)


def test_matrix_round_trip_and_rotate(rng):
    q = random_quats(rng, 100)
    back = quat.from_matrix(quat.to_matrix(q))
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-12)
    v = rng.normal(size=(100, 3))
    np.testing.assert_allclose(quat.rotate(q, v), np.einsum("nab,nb->na", quat.to_matrix(q), v), atol=1e-12)


def test_inverse_and_conjugate(rng):
    q = random_quats(rng, 20)
    np.testing.assert_allclose(quat.multiply(q, quat.conjugate(q)), quat.identity((20,)), atol=1e-12)
    s = q * 3.0
    np.testing.assert_allclose(quat.multiply(s, quat.inverse(s)), quat.identity((20,)), atol=1e-12)


@pytest.mark.parametrize("order", quat.EULER_ORDERS)
def test_euler_matches_scipy_and_round_trips(rng, order):
    e = rng.uniform(-np.pi, np.pi, size=(200, 3))
    e[:, 1] *= 0.45  # keep the middle angle inside its principal range
    q = quat.from_euler(e, order)
    ref = quat.from_xyzw(Rotation.from_euler(order, e).as_quat())
    np.testing.assert_allclose(np.abs(np.sum(q * ref, axis=-1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat.to_euler(q, order), e, atol=1e-9)


def test_rotvec_round_trip_including_tiny_angles(rng):
    axis = rng.normal(size=(50, 3))
    r = axis / np.linalg.norm(axis, axis=1, keepdims=True) * rng.uniform(0.0, 3.0, size=(50, 1))
    r[:5] *= 1e-10
    np.testing.assert_allclose(quat.to_rotvec(quat.from_rotvec(r)), r, atol=1e-12)


def test_slerp_endpoints_and_midpoint(rng):
    a, b = random_quats(rng, 10), random_quats(rng, 10)
    np.testing.assert_allclose(np.abs(np.sum(quat.slerp(a, b, np.zeros(10)) * a, -1)), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(quat.slerp(a, b, np.ones(10)) * b, -1)), 1.0, atol=1e-12)
    mid = quat.slerp(a, b, np.full(10, 0.5))
    np.testing.assert_allclose(quat.angle_between(a, mid), quat.angle_between(mid, b), atol=1e-9)


def test_sign_continuity(rng):
    q = random_quats(rng, 30)
    flipped = q * np.where(rng.random(30) < 0.5, -1.0, 1.0)[:, None]
    c = quat.sign_continuity(flipped)
    assert np.all(np.sum(c[1:] * c[:-1], axis=-1) >= 0)
    np.testing.assert_allclose(np.abs(c), np.abs(q))


def test_tangent_projection_is_orthogonal(rng):
    q, g = random_quats(rng, 40), rng.normal(size=(40, 4))
    np.testing.assert_allclose(np.sum(quat.tangent_project(g, q) * q, axis=-1), 0.0, atol=1e-12)


def test_between_vectors_including_opposite(rng):
    u = rng.normal(size=(30, 3))
    v = rng.normal(size=(30, 3))
    v[:3] = -u[:3]
    q = quat.between_vectors(u, v)
    un, vn = u / np.linalg.norm(u, axis=1, keepdims=True), v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(quat.rotate(q, un), vn, atol=1e-9)


def test_cross_matches_numpy_with_broadcasting(rng):
    a, b = rng.normal(size=(7, 1, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(quat.cross(a, b), np.cross(a, b), atol=1e-14)


def test_forward_kinematics_by_depth_matches_joint_by_joint(rng):
    from refm_opt.kinematic_chain import chain_forward, depth_levels

    parents = np.array([-1, 0, 1, 0, 3, 2, 5, 4, 1, 8])  # two branches of different depths
    assert [lvl.tolist() for lvl in depth_levels(parents)] == [[0], [1, 3], [2, 4, 8], [5, 7, 9], [6]]
    T, J = 6, parents.size
    offsets, rot = rng.normal(size=(J, 3)), quat.normalize(rng.normal(size=(T, J, 4)))
    root, moved = rng.normal(size=(T, 3)), rng.normal(size=(T, J, 3))
    for translations in (None, moved):
        pos, wrot = chain_forward(parents, offsets, rot, root, translations)
        for j in range(1, J):
            p = parents[j]
            off = offsets[j] if translations is None else translations[:, j]
            np.testing.assert_allclose(pos[:, j], pos[:, p] + quat.rotate(wrot[:, p], off), atol=1e-12)
            np.testing.assert_allclose(wrot[:, j], quat.multiply(wrot[:, p], rot[:, j]), atol=1e-12)
        np.testing.assert_allclose(pos[:, 0], root)
