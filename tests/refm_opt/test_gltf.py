import base64

import numpy as np
import pygltflib
import pytest

from refm_opt.errors import InputError
from refm_opt.io.gltf_buffers import BufferReader
from refm_opt.io.gltf_read import read_gltf_character, read_gltf_motion
from refm_opt.io.gltf_write import glb_bytes, write_glb
from refm_opt.kinematics import motion_world


def test_glb_round_trip_character_and_motion(tmp_path, demo_target, demo_clip):
    from refm_opt.pipeline import RetargetOptions, retarget

    result = retarget(demo_clip, demo_target, RetargetOptions())
    ch = demo_target.character
    path = tmp_path / "out.glb"
    write_glb(path, ch.skeleton, ch, result.motion)
    back = read_gltf_character(path)
    assert back.skeleton.names == ch.skeleton.names
    np.testing.assert_allclose(back.vertices, ch.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, ch.faces)
    np.testing.assert_allclose(back.skeleton.rest_world[0], ch.skeleton.rest_world[0], atol=1e-6)
    rig, motion = read_gltf_motion(path)
    assert motion.num_frames == result.motion.num_frames and motion.fps == result.motion.fps
    p0, _ = motion_world(ch.skeleton, result.motion)
    p1, _ = motion_world(rig.skeleton, motion)
    np.testing.assert_allclose(p1, p0, atol=1e-5)


def test_glb_resample_to_other_fps(tmp_path, demo_target, demo_clip):
    from refm_opt.pipeline import RetargetOptions, retarget

    result = retarget(demo_clip, demo_target, RetargetOptions())
    path = tmp_path / "out.glb"
    write_glb(path, demo_target.skeleton, demo_target.character, result.motion)
    _, m30 = read_gltf_motion(path, fps=30)
    assert m30.fps == 30 and m30.num_frames == (result.motion.num_frames - 1) // 2 + 1
    p0, _ = motion_world(demo_target.skeleton, result.motion)
    p1, _ = motion_world(demo_target.skeleton, m30)
    np.testing.assert_allclose(p1, p0[::2], atol=1e-5)


def _doc_with(data: bytes, accessors, views) -> pygltflib.GLTF2:
    doc = pygltflib.GLTF2()
    doc.buffers = [pygltflib.Buffer(byteLength=len(data), uri="data:application/octet-stream;base64," +
                                    base64.b64encode(data).decode())]
    doc.bufferViews = views
    doc.accessors = accessors
    return doc


def test_accessors_strided_normalised_sparse(tmp_path):
    floats = np.arange(12, dtype=np.float32).reshape(4, 3)
    strided = np.zeros((4, 4), np.float32)
    strided[:, :3] = floats  # 16-byte stride, 12-byte elements
    ubytes = np.array([[255, 0, 128, 0], [0, 255, 0, 0]], np.uint8)
    idx = np.array([1, 3], np.uint16)
    vals = np.array([[100, 101, 102], [200, 201, 202]], np.float32)
    blob = strided.tobytes() + ubytes.tobytes() + idx.tobytes() + vals.tobytes()
    o1 = strided.nbytes
    o2 = o1 + ubytes.nbytes
    o3 = o2 + idx.nbytes
    views = [
        pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=strided.nbytes, byteStride=16),
        pygltflib.BufferView(buffer=0, byteOffset=o1, byteLength=ubytes.nbytes),
        pygltflib.BufferView(buffer=0, byteOffset=o2, byteLength=idx.nbytes),
        pygltflib.BufferView(buffer=0, byteOffset=o3, byteLength=vals.nbytes),
    ]
    accessors = [
        pygltflib.Accessor(bufferView=0, componentType=5126, count=4, type="VEC3"),
        pygltflib.Accessor(bufferView=1, componentType=5121, count=2, type="VEC4", normalized=True),
        pygltflib.Accessor(componentType=5126, count=4, type="VEC3", sparse=pygltflib.Sparse(
            count=2, indices=pygltflib.AccessorSparseIndices(bufferView=2, componentType=5123),
            values=pygltflib.AccessorSparseValues(bufferView=3))),
    ]
    reader = BufferReader(_doc_with(blob, accessors, views), tmp_path / "x.gltf")
    np.testing.assert_array_equal(reader.accessor(0), floats)
    np.testing.assert_allclose(reader.accessor(1), ubytes / 255.0)
    sparse = reader.accessor(2)
    np.testing.assert_array_equal(sparse[[0, 2]], 0.0)
    np.testing.assert_array_equal(sparse[[1, 3]], vals)


def test_truncated_glb_is_reported(tmp_path, demo_paths):
    data = demo_paths[1].read_bytes()
    bad = tmp_path / "cut.glb"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as err:
        read_gltf_character(bad)
    assert str(bad) in str(err.value)


def test_character_without_skin_is_rejected(tmp_path):
    import trimesh

    mesh = trimesh.creation.box()
    path = tmp_path / "box.glb"
    mesh.export(path)
    with pytest.raises(InputError, match="no skin"):
        read_gltf_character(path)


def test_node_cycle_is_rejected(tmp_path, demo_target):
    doc = pygltflib.GLTF2().load_from_bytes(glb_bytes(demo_target.skeleton, demo_target.character))
    doc.nodes[1].children = list(doc.nodes[1].children or []) + [0]
    path = tmp_path / "cycle.glb"
    doc.save(str(path))
    with pytest.raises(InputError, match="two parents|cycle"):
        read_gltf_character(path)


def _with_rotation_key(tmp_path, demo_target, demo_clip, scale, name):
    """The demo motion as a GLB whose first rotation channel's key 2 is multiplied by ``scale``."""
    from refm_opt.pipeline import RetargetOptions, retarget

    ch = demo_target.character
    motion = retarget(demo_clip, demo_target, RetargetOptions(frames="0:6")).motion
    doc = pygltflib.GLTF2().load_from_bytes(glb_bytes(ch.skeleton, ch, motion))
    anim = doc.animations[0]
    channel = next(c for c in anim.channels if c.target.path == "rotation")
    accessor = doc.accessors[anim.samplers[channel.sampler].output]
    start = (doc.bufferViews[accessor.bufferView].byteOffset or 0) + (accessor.byteOffset or 0) + 2 * 16
    blob = bytearray(doc.binary_blob())
    key = np.frombuffer(bytes(blob[start:start + 16]), "<f4")
    blob[start:start + 16] = (key * scale).astype("<f4").tobytes()
    doc.set_binary_blob(bytes(blob))
    path = tmp_path / name
    doc.save(str(path))
    return path


def test_rotation_keys_off_unit_length_are_refused(tmp_path, demo_target, demo_clip):
    path = _with_rotation_key(tmp_path, demo_target, demo_clip, 0.0, "zero_key.glb")
    with pytest.raises(InputError, match="rotation keyframe 2 is not a unit quaternion .length 0.") as err:
        read_gltf_motion(path)
    assert str(path) in str(err.value)
    # Within the Khronos validator's tolerance (quantised keys) the key is read as its unit quaternion.
    exact = _with_rotation_key(tmp_path, demo_target, demo_clip, 1.0, "exact.glb")
    rounded = _with_rotation_key(tmp_path, demo_target, demo_clip, 1.005, "rounded.glb")
    (_, a), (_, b) = read_gltf_motion(exact), read_gltf_motion(rounded)
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-6)


def test_reads_shared_quaternius_characters(shared_data):
    for name in ("Superhero_Male_FullBody", "Superhero_Female_FullBody"):
        ch = read_gltf_character(shared_data / "characters" / "quaternius" / f"{name}.gltf")
        assert ch.skeleton.num_joints == 65
        assert 8000 < ch.num_vertices < 10000
        assert 1.6 < ch.vertices[:, 1].max() < 1.9  # metres, Y up
        np.testing.assert_allclose(ch.skin_weights.sum(axis=1), 1.0, atol=1e-6)


def test_channel_interpolation_modes():
    from refm_opt.io.gltf_read import _sample_channel

    times = np.array([0.0, 1.0])
    vals = np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 6.0]])
    at = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(_sample_channel(times, vals, "LINEAR", at, False)[1], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(_sample_channel(times, vals, "STEP", at, False)[1], [0.0, 0.0, 0.0])
    cubic = np.stack([np.zeros((2, 3)), vals, np.zeros((2, 3))], axis=1).reshape(6, 3)  # in-tangent, value, out-tangent
    np.testing.assert_allclose(_sample_channel(times, cubic, "CUBICSPLINE", at, False), [[0, 0, 0], [1, 2, 3], [2, 4, 6]])
    m = vals[1] - vals[0]  # tangents equal to the chord's slope: the Hermite curve is the straight line
    line = np.array([m, vals[0], m, m, vals[1], m])
    np.testing.assert_allclose(_sample_channel(times, line, "CUBICSPLINE", np.array([0.25]), False), [[0.5, 1.0, 1.5]])
