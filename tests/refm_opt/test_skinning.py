"""Linear blend skinning: the rest pose gives the rest mesh, a rigid turn turns it, subsets agree."""

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.kinematics import forward_kinematics
from refm_opt.skinning import BlendSkinner, skin_vertices, vertex_normals


def _frames(skeleton, turn=None):
    rot = np.array(np.broadcast_to(skeleton.rest_rotations, (1, skeleton.num_joints, 4)))
    if turn is not None:
        rot[0, 0] = quat.multiply(turn, rot[0, 0])
    return forward_kinematics(skeleton, rot, skeleton.offsets[None, 0])


def test_rest_pose_reproduces_the_mesh_and_its_normals(demo_target):
    ch = demo_target.character
    pos, rot = _frames(ch.skeleton)
    normals = vertex_normals(ch.vertices, ch.faces)
    verts, posed_normals = BlendSkinner(ch, normals).vertices_and_normals(pos, rot)
    np.testing.assert_allclose(verts[0], ch.vertices, atol=1e-9)
    np.testing.assert_allclose(posed_normals[0], normals, atol=1e-9)


def test_a_turn_of_the_root_turns_every_vertex_and_subsets_agree(demo_target):
    ch = demo_target.character
    turn = quat.from_axis_angle(np.array([0.0, 1, 0]), 0.7)
    pos, rot = _frames(ch.skeleton, turn)
    verts = skin_vertices(ch, pos, rot)[0]
    root = ch.skeleton.offsets[0]
    np.testing.assert_allclose(verts, quat.rotate(turn, ch.vertices - root) + root, atol=1e-9)
    ids = np.array([0, 5, len(ch.vertices) - 1])
    np.testing.assert_allclose(skin_vertices(ch, pos, rot, ids)[0], verts[ids], atol=1e-12)


def test_normals_not_renormalised_keep_their_directions(demo_target):
    """``unit=False`` gives the blended normals before renormalisation: the unit ones times a positive length."""
    ch = demo_target.character
    pos, rot = _frames(ch.skeleton, quat.from_axis_angle(np.array([1.0, 0, 0]), 0.4))
    rot = rot.copy()
    rot[0, 3:] = quat.multiply(quat.from_axis_angle(np.array([0.0, 0, 1]), 0.8), rot[0, 3:])  # the joints blend
    skinner = BlendSkinner(ch, vertex_normals(ch.vertices, ch.faces))
    verts, unit = skinner.vertices_and_normals(pos, rot)
    verts_raw, raw = skinner.vertices_and_normals(pos, rot, unit=False)
    np.testing.assert_array_equal(verts_raw, verts)
    length = np.linalg.norm(raw[0], axis=1)
    assert length.min() > 0 and np.ptp(length) > 1e-3  # not unit length everywhere
    np.testing.assert_allclose(raw[0], unit[0] * length[:, None], atol=1e-12)


def test_normals_of_a_tetrahedron_point_outwards():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    n = vertex_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(np.sum(n * (v - v.mean(axis=0)), axis=1) > 0)
