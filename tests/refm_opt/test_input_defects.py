"""The defects a fuzzing pass found, one small file each: exit 2, one line naming the file and place, nothing written."""

import json
import os
import stat

import numpy as np
import pytest

from refm_opt.cli import main
from refm_opt.errors import InputError
from refm_opt.io.bvh import bvh_text, read_bvh
from bvh_samples import SMALL


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    return code, err


def _assert_refused(code, err, *fragments):
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("refm: error: ") and "Traceback" not in err, err
    for f in fragments:
        assert str(f) in err, err


def _retarget(source, target, output, *extra):
    return ["retarget", source, "--target", target, "-o", output, *extra]


def test_deeply_nested_bvh_reads_without_recursion(tmp_path, capsys, demo_paths):
    depth = 5000
    lines = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
    for k in range(1, depth):
        lines += [f"JOINT J{k}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Yrotation Xrotation"]
    lines += ["}"] * depth + ["MOTION", "Frames: 1", "Frame Time: 0.033333", " ".join(["0"] * (6 + 3 * (depth - 1)))]
    path = tmp_path / "deep.bvh"
    path.write_text("\n".join(lines) + "\n")
    clip = read_bvh(path, units="m")
    assert clip.skeleton.num_joints == depth
    assert bvh_text(clip.skeleton, clip.motion).count("JOINT") == depth - 1  # the writer needs no recursion either
    out = tmp_path / "out.glb"
    code, err = _run(_retarget(path, demo_paths[1], out), capsys)
    _assert_refused(code, err, path, "cannot map the rig")
    assert not out.exists()


def _gltf(tmp_path, edit, name="bad.gltf"):
    from evaluation.fuzz_seeds import write_seed_files

    seed = write_seed_files(tmp_path)["gltf"]
    doc = json.loads(seed.read_text())
    edit(doc)
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("case, edit, field, message", [
    ("missing mesh", lambda d: d["nodes"][-1].update(mesh=7), "nodes[3].mesh", "refers to meshes[7]"),
    ("missing accessor", lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=99),
     "meshes[0].primitives[0].attributes.POSITION", "refers to accessors[99]"),
    ("negative index", lambda d: d["nodes"][-1].update(skin=-1), "nodes[3].skin", "must be at least 0"),
    ("non-integer index", lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(WEIGHTS_0="x"),
     "meshes[0].primitives[0].attributes.WEIGHTS_0", "expected an integer"),
    ("fractional index", lambda d: d["skins"][0].update(joints=[0, 1.0, 2]), "skins[0].joints[1]", "expected an integer"),
    # What the Khronos glTF-Validator calls DUPLICATE_ELEMENTS, ROTATION_NON_UNIT and UNKNOWN_ASSET_MAJOR_VERSION.
    ("joint listed twice", lambda d: d["skins"][0].update(joints=[0, 1, 1]), "skins[0].joints[2]",
     "nodes[1] is listed twice (also at skins[0].joints[1])"),
    ("scene root listed twice", lambda d: d["scenes"][0].update(nodes=[0, 3, 0]), "scenes[0].nodes[2]", "listed twice"),
    ("zero rotation", lambda d: d["nodes"][1].update(rotation=[0, 0, 0, 0]), "nodes[1].rotation", "length 0"),
    ("non-unit rotation", lambda d: d["nodes"][1].update(rotation=[0, 0, 0, 1.5]), "nodes[1].rotation", "length 1.5"),
    ("glTF 1.0", lambda d: d["asset"].update(version="1.0"), "asset.version", "glTF 1.0 is not supported"),
])
def test_gltf_bad_fields_name_the_field(tmp_path, capsys, demo_paths, case, edit, field, message):
    path = _gltf(tmp_path, edit)
    out = tmp_path / "out.bvh"
    code, err = _run(_retarget(demo_paths[0], path, out), capsys)
    _assert_refused(code, err, path, f"field {field}", message)
    assert not out.exists()


def test_gltf_rotation_within_the_validators_tolerance_is_normalised(tmp_path):
    from refm_opt.io.gltf_schema import checked_document

    path = _gltf(tmp_path, lambda d: d["nodes"][1].update(rotation=[0, 0.603, 0, 0.804]))  # length 1.005
    doc = checked_document(json.loads(path.read_text()), path)
    np.testing.assert_allclose(doc["nodes"][1]["rotation"], [0, 0.6, 0, 0.8], atol=1e-12)
    read_gltf(path)


@pytest.mark.parametrize("uri", ["../../../etc/passwd", "/etc/passwd", "file:///etc/passwd", "http://example.com/a.bin",
                                 "sub/../../outside.bin"])
def test_gltf_buffer_uri_outside_the_folder_is_refused(tmp_path, uri):
    path = _gltf(tmp_path, lambda d: d["buffers"][0].update(uri=uri))
    with pytest.raises(InputError, match="refused") as err:
        read_gltf(path)
    assert "field buffers[0].uri" in str(err.value)


def read_gltf(path):
    from refm_opt.io.gltf_read import read_gltf_character

    return read_gltf_character(path)


def test_gltf_buffer_in_a_subfolder_is_read(tmp_path):
    import base64

    def move_out(d):
        blob = base64.b64decode(d["buffers"][0]["uri"].split(",", 1)[1])
        (tmp_path / "bin").mkdir()
        (tmp_path / "bin" / "data.bin").write_bytes(blob)
        d["buffers"][0]["uri"] = "bin/data.bin"

    assert read_gltf(_gltf(tmp_path, move_out)).num_vertices == 5


def _glb_with_weights(tmp_path, name, edit):
    """The fuzz seed's chain character as GLB, its WEIGHTS_0 rows (V, 4) changed by ``edit`` in place."""
    from evaluation.fuzz_seeds import _chain
    from refm_opt.io.gltf_write import gltf_document

    skeleton, character, _ = _chain()
    doc, blob = gltf_document(skeleton, character)
    view = doc.bufferViews[doc.accessors[doc.meshes[0].primitives[0].attributes.WEIGHTS_0].bufferView]
    data = bytearray(blob)
    span = slice(view.byteOffset, view.byteOffset + view.byteLength)
    w = np.frombuffer(bytes(data[span]), np.float32).reshape(-1, 4).copy()
    edit(w)
    data[span] = w.tobytes()
    doc.set_binary_blob(bytes(data))
    path = tmp_path / name
    path.write_bytes(b"".join(doc.save_to_bytes()))
    return path


def test_negative_skin_weight_names_the_vertex(tmp_path):
    def edit(w):
        w[2] = [1.2, -0.2, 0, 0]

    path = _glb_with_weights(tmp_path, "neg.glb", edit)
    with pytest.raises(InputError, match="vertex 2 has a negative skin weight -0.2") as err:
        read_gltf(path)
    assert str(path) in str(err.value)


def test_all_zero_weight_rows_are_bound_and_counted(tmp_path, caplog):
    def edit(w):
        w[[3, 4]] = 0.0

    path = _glb_with_weights(tmp_path, "zero.glb", edit)
    with caplog.at_level("WARNING"):
        ch = read_gltf(path)
    assert "2 vertices have all-zero skin weights" in caplog.text
    np.testing.assert_array_equal(ch.skin_weights[[3, 4], 0], 1.0)
    np.testing.assert_array_equal(ch.skin_joints[[3, 4], 0], 0)  # the mesh node hangs from no joint: the root


def test_unwritable_outputs_are_refused_and_leave_nothing(tmp_path, capsys, demo_paths):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    folder = tmp_path / "a_folder.bvh"
    folder.mkdir()
    for out, fragment in ((blocker / "out.bvh", "cannot write here"), (folder, "names a folder"),
                          ("/proc/refm_out.bvh", "cannot write")):
        code, err = _run(_retarget(demo_paths[0], demo_paths[1], out, "--frames", "0:10"), capsys)
        _assert_refused(code, err, out, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "a_folder.bvh"]
    assert list(folder.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders; the case needs an ordinary user")
def test_read_only_folder_is_refused(tmp_path, capsys, demo_paths):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    code, err = _run(_retarget(demo_paths[0], demo_paths[1], ro / "out.bvh", "--frames", "0:10"), capsys)
    _assert_refused(code, err, ro / "out.bvh", "cannot write")


def test_failing_report_leaves_no_motion_output(tmp_path, capsys, demo_paths):
    (tmp_path / "blocker").write_text("x")
    out = tmp_path / "out.bvh"
    report = tmp_path / "blocker" / "report.json"
    code, err = _run(_retarget(demo_paths[0], demo_paths[1], out, "--frames", "0:10", "--report", report), capsys)
    _assert_refused(code, err, report)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


@pytest.mark.parametrize("fps", ["nan", "-30", "0", "2e8", "inf", "abc"])
def test_bad_fps_is_refused(tmp_path, capsys, demo_paths, fps):
    out = tmp_path / "out.bvh"
    code, err = _run(_retarget(demo_paths[0], demo_paths[1], out, "--fps", fps), capsys)
    _assert_refused(code, err, "--fps", "frame rate")
    assert not out.exists()


def test_header_with_fewer_frames_than_the_file_holds_is_refused(tmp_path):
    path = tmp_path / "short_header.bvh"
    path.write_text(SMALL.replace("Frames: 3", "Frames: 2"))
    with pytest.raises(InputError, match="the header says 2 frames but the file holds 3") as err:
        read_bvh(path)
    assert f"{path}, line 35" in str(err.value)  # the first frame past the declared count


def test_tiny_frame_time_is_refused_and_written_frame_times_read_back(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(SMALL.replace("Frame Time: 0.0333333", "Frame Time: 1e-300"))
    with pytest.raises(InputError, match=r"frame rate must be in \(0, 1000\]") as err:
        read_bvh(path)
    assert "line 32" in str(err.value)
    clip = read_bvh(_write_small(tmp_path), units="cm")
    for fps in (1000.0, 119.88, 0.5):
        from refm_opt.skeleton import Motion

        m = Motion(clip.motion.rotations, clip.motion.root_translation, fps, clip.motion.joint_translations)
        back = tmp_path / "back.bvh"
        back.write_text(bvh_text(clip.skeleton, m))
        assert read_bvh(back).motion.fps == pytest.approx(fps, rel=1e-9)


def _write_small(tmp_path):
    path = tmp_path / "small.bvh"
    path.write_text(SMALL)
    return path


def test_mapping_file_that_is_a_fifo_or_not_utf8_is_refused(tmp_path, capsys, demo_paths):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # read_text would block on it forever
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes("[joints]\nHips = \"Hüfte\"\n".encode("latin-1"))
    out = tmp_path / "out.bvh"
    for mapping, fragments in ((fifo, ("is a FIFO, not a regular file",)),
                               (latin1, ("the mapping file is not UTF-8 text", "byte 18"))):
        code, err = _run(_retarget(*demo_paths[:2], out, "--map", mapping), capsys)
        _assert_refused(code, err, mapping, *fragments)
    assert not out.exists()


def test_folder_and_fifo_inputs_say_what_they_are(tmp_path, capsys, demo_paths):
    folder = tmp_path / "clip.bvh"
    folder.mkdir()
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    out = tmp_path / "out.glb"
    for source, what in ((folder, "is a folder, not a file"), (fifo, "is a FIFO, not a regular file")):
        code, err = _run(_retarget(source, demo_paths[1], out), capsys)
        _assert_refused(code, err, source, what)
    code, err = _run(_retarget(demo_paths[0], fifo.with_suffix(".glb"), out), capsys)
    _assert_refused(code, err, "no such file")
    assert not out.exists()
