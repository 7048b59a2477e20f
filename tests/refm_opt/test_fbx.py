"""FBX: files written by real Blender 5.0.1 (``tests/data/blender/fbx``) read as their GLB twins; output through Blender."""

import gzip
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from refm_opt.cli import main
from refm_opt.errors import InputError
from refm_opt.io.fbx_read import read_fbx
from refm_opt.io.fbx_write import SETUP_HINT, blender_python, blender_works, fbx_bytes
from refm_opt.io.loaders import load_clip, load_target
from refm_opt.kinematics import motion_world
from fixture_files import TEST_DATA

FIXTURES = TEST_DATA / "blender" / "fbx"
VARIANTS = {  # file -> (twin, declared metres per unit, leaf bones)
    "walk60_cm_yup.fbx": ("walk60_twin.glb", 0.01, False),
    "walk60_m_yup_leaf.fbx": ("walk60_twin.glb", 1.0, True),
    "walk60_cm_zup.fbx": ("walk60_twin.glb", 0.01, False),
    "walk30_m_zup_leaf.fbx": ("walk30_twin.glb", 1.0, True),
}


@pytest.fixture(scope="module")
def unpacked(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fbx")
    for packed in FIXTURES.glob("*.gz"):
        (folder / packed.stem).write_bytes(gzip.decompress(packed.read_bytes()))
    return folder


def _weights_by_name(character, names, rows, columns):
    """(len(rows), len(columns)) skin weights of ``character``'s vertices ``rows``, one column per joint name."""
    col = {n: k for k, n in enumerate(columns)}
    out = np.zeros((len(rows), len(columns)))
    for slot in range(character.skin_joints.shape[1]):
        cols = [col[names[j]] for j in character.skin_joints[rows, slot]]
        np.add.at(out, (np.arange(len(rows)), cols), character.skin_weights[rows, slot])
    return out


def _world(skeleton, motion):
    pos, _ = motion_world(skeleton, motion)
    return {n: pos[:, j] for j, n in enumerate(skeleton.names)}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_fbx_reads_as_its_glb_twin(unpacked, name):
    twin_name, unit_m, leaf = VARIANTS[name]
    fbx = read_fbx(unpacked / name)
    twin_clip, twin = load_clip(unpacked / twin_name), load_target(unpacked / twin_name)
    assert fbx.unit_m == unit_m
    assert fbx.skeleton.num_joints == 65 + (13 if leaf else 0)  # Blender's leaf bones are extra end joints
    assert fbx.motion.fps == twin_clip.motion.fps and fbx.motion.num_frames == twin_clip.motion.num_frames
    ours, theirs = _world(fbx.skeleton, fbx.motion), _world(twin_clip.skeleton, twin_clip.motion)
    rest_ours = dict(zip(fbx.skeleton.names, fbx.skeleton.rest_world[0]))
    rest_theirs = dict(zip(twin.skeleton.names, twin.skeleton.rest_world[0]))
    for joint in twin.skeleton.names:
        np.testing.assert_allclose(ours[joint], theirs[joint], atol=1e-4, err_msg=joint)
        np.testing.assert_allclose(rest_ours[joint], rest_theirs[joint], atol=1e-4, err_msg=joint)
    # The skinned mesh: the same vertices (within 1e-4 m, in any order) with the same weights per joint.
    a, b = fbx.character, twin.character
    dist, match = cKDTree(b.vertices).query(a.vertices)
    assert a.num_vertices == b.num_vertices and dist.max() < 1e-4
    columns = fbx.skeleton.names
    wa = _weights_by_name(a, fbx.skeleton.names, np.arange(a.num_vertices), columns)
    wb = _weights_by_name(b, twin.skeleton.names, match, columns)
    assert np.abs(wa - wb).max() < 0.01


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_each_fbx_clip_to_bvh_equals_its_glb_twin(unpacked, tmp_path, name):
    twin = unpacked / VARIANTS[name][0]
    for source, out in ((unpacked / name, tmp_path / "from_fbx.bvh"), (twin, tmp_path / "from_glb.bvh")):
        assert main(["retarget", str(source), "--target", str(twin), "-o", str(out)]) == 0
    a, b = load_clip(tmp_path / "from_fbx.bvh"), load_clip(tmp_path / "from_glb.bvh")
    assert a.motion.num_frames == b.motion.num_frames
    np.testing.assert_allclose(motion_world(a.skeleton, a.motion)[0], motion_world(b.skeleton, b.motion)[0], atol=1e-4)


def test_fbx_character_with_a_bvh_clip_gives_glb_and_bvh(unpacked, tmp_path, demo_paths, capsys):
    target = unpacked / "walk60_m_yup_leaf.fbx"
    for out in ("out.glb", "out.bvh"):
        assert main(["retarget", str(demo_paths[0]), "--target", str(target), "-o", str(tmp_path / out),
                     "--frames", "0:30", "--report", str(tmp_path / f"{out}.json")]) == 0
    glb, bvh = load_target(tmp_path / "out.glb"), load_clip(tmp_path / "out.bvh")
    assert glb.character.num_vertices == read_fbx(target, animation=None).character.num_vertices
    assert bvh.motion.num_frames == 30
    assert main(["info", str(target)]) == 0
    out = capsys.readouterr().out
    assert "mixamo: 65/65" in out and "motion    12 frames at 60 fps" in out


def test_animation_by_name_and_bad_names(unpacked):
    fbx = read_fbx(unpacked / "walk60_cm_yup.fbx")
    assert len(fbx.animations) == 1
    assert read_fbx(unpacked / "walk60_cm_yup.fbx", animation=fbx.animations[0]).motion.num_frames == 12
    with pytest.raises(InputError, match="no animation named 'run'"):
        read_fbx(unpacked / "walk60_cm_yup.fbx", animation="run")
    with pytest.raises(InputError, match="animation 3 does not exist"):
        load_clip(unpacked / "walk60_cm_yup.fbx", animation=3)


def test_truncated_fbx_names_the_byte(tmp_path):
    data = (FIXTURES / "chain.fbx").read_bytes()
    bad = tmp_path / "cut.fbx"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as err:
        load_target(bad)
    assert str(bad) in str(err.value) and "byte " in str(err.value)


needs_blender = pytest.mark.skipif(not blender_works(blender_python()),
                                   reason=f"Blender (bpy) not installed: {SETUP_HINT}; CI runs it")


@needs_blender
def test_glb_to_fbx_to_read_back_keeps_joints_skin_and_frames(unpacked, tmp_path):
    source = unpacked / "walk60_twin.glb"
    clip, target = load_clip(source), load_target(source)
    path = tmp_path / "written.fbx"
    path.write_bytes(fbx_bytes(target.skeleton, target.character, clip.motion))
    back = read_fbx(path)
    assert back.motion.num_frames == clip.motion.num_frames and back.motion.fps == clip.motion.fps
    assert set(back.skeleton.names) == set(target.skeleton.names)
    ours, theirs = _world(back.skeleton, back.motion), _world(clip.skeleton, clip.motion)
    for joint in target.skeleton.names:
        np.testing.assert_allclose(ours[joint], theirs[joint], atol=1e-4, err_msg=joint)
    dist, match = cKDTree(target.character.vertices).query(back.character.vertices)
    assert back.character.num_vertices == target.character.num_vertices and dist.max() < 1e-4
    columns = target.skeleton.names
    w_back = _weights_by_name(back.character, back.skeleton.names, np.arange(back.character.num_vertices), columns)
    w_src = _weights_by_name(target.character, target.skeleton.names, match, columns)
    assert np.abs(w_back - w_src).max() < 0.01


@needs_blender
def test_retarget_writes_fbx_through_the_cli(tmp_path, demo_paths):
    out = tmp_path / "walk.fbx"
    assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(out), "--frames", "0:20"]) == 0
    back = read_fbx(out)
    assert back.motion.num_frames == 20 and back.character.num_vertices == load_target(demo_paths[1]).character.num_vertices


def test_fbx_output_without_blender_says_how_to_get_it(tmp_path, demo_paths, monkeypatch, capsys):
    monkeypatch.setenv("REFM_BLENDER_PYTHON", str(tmp_path / "no_such_python"))
    out = tmp_path / "walk.fbx"
    assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(out), "--frames", "0:5"]) == 2
    assert "refm setup-blender" in capsys.readouterr().err
    assert not out.exists()
