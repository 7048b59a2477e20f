"""BVH position channels: the absolute (Blender) and relative (iClone) conventions and the ``auto`` rule."""

import numpy as np
import pytest

from refm_opt.io.bvh import bvh_text, read_bvh, write_bvh
from refm_opt.io.bvh_positions import choose_convention
from refm_opt.kinematics import motion_world
from fixture_files import TEST_DATA

# A Blender-style file: the root OFFSET is the rest head (hips 78 cm above the feet), the channels the absolute
# position (a crouch: hips at 65 cm, feet on the floor).
BLENDER_STYLE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 78 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 60 0
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -39 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -39 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333333
5 65 10 0 0 0 0 0 0 0 -33.5573 0 0 67.1146 0
6 65 12 0 0 0 0 0 0 0 -33.5573 0 0 67.1146 0
7 65 14 0 0 0 0 0 0 0 -33.5573 0 0 67.1146 0
"""


def _write(tmp_path, text, name="clip.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_blender_style_file_reads_hips_where_the_channels_put_them(tmp_path):
    clip = read_bvh(_write(tmp_path, BLENDER_STYLE), units="cm")
    assert clip.positions.convention == "absolute"
    assert "root OFFSET is non-zero" in clip.positions.reason
    np.testing.assert_allclose(clip.motion.root_translation[:, 1], 0.65)
    np.testing.assert_allclose(clip.motion.root_translation[:, 0], [0.05, 0.06, 0.07])
    relative = read_bvh(_write(tmp_path, BLENDER_STYLE), units="cm", positions="relative")
    np.testing.assert_allclose(relative.motion.root_translation[:, 1], 1.43)  # the old, always-adding reading
    assert relative.positions.reason == "relative as requested"


def test_iclone_style_file_reads_relative(tmp_path):
    # The same pose written the iClone way: channels hold the displacement from the OFFSET.
    lines = BLENDER_STYLE.splitlines()
    rows = [r.split() for r in lines[-3:]]
    for r in rows:
        r[1] = str(float(r[1]) - 78.0)
    text = "\n".join(lines[:-3] + [" ".join(r) for r in rows]) + "\n"
    clip = read_bvh(_write(tmp_path, text), units="cm")
    assert clip.positions.convention == "relative"
    np.testing.assert_allclose(clip.motion.root_translation[:, 1], 0.65)


def test_zero_root_offset_reads_the_same_either_way(demo_paths):
    auto, absolute, relative = (read_bvh(demo_paths[0], positions=p) for p in ("auto", "absolute", "relative"))
    assert "both conventions read the same" in auto.positions.reason
    np.testing.assert_array_equal(absolute.motion.root_translation, relative.motion.root_translation)


@pytest.mark.parametrize("convention", ["absolute", "relative"])
def test_round_trip_in_both_conventions(tmp_path, convention):
    a = read_bvh(_write(tmp_path, BLENDER_STYLE), units="cm")
    out = tmp_path / f"{convention}.bvh"
    write_bvh(out, a.skeleton, a.motion, a.channels, units="cm", positions=convention)
    for requested in ("auto", convention):
        b = read_bvh(out, units="cm", positions=requested)
        assert b.positions.convention == convention
        pa, _ = motion_world(a.skeleton, a.motion)
        pb, _ = motion_world(b.skeleton, b.motion)
        np.testing.assert_allclose(pb, pa, atol=1e-7)
    first_row = out.read_text().splitlines()[-3].split()
    assert float(first_row[1]) == pytest.approx(65.0 if convention == "absolute" else -13.0)


def test_new_files_are_written_absolute(tmp_path):
    a = read_bvh(_write(tmp_path, BLENDER_STYLE), units="cm")
    text = bvh_text(a.skeleton, a.motion, a.channels, units="cm")
    assert text.splitlines()[-3].split()[:3] == ["5", "65", "10"]


def _blender_import_root_heights(text: str) -> tuple[float, np.ndarray]:
    """Blender's importer rule (io_anim_bvh/import_bvh.py): pose location = channel - OFFSET, so the root's final
    head is the channel itself. Returns the root OFFSET height and the root height per frame (file units), read
    independently of refm's reader (the root's first three channels are X/Y/Z position in refm's layout)."""
    lines = text.splitlines()
    offset_y = float(next(ln for ln in lines if "OFFSET" in ln).split()[2])
    start = lines.index("MOTION") + 3
    rows = np.array([[float(x) for x in ln.split()[:3]] for ln in lines[start:] if ln.strip()])
    return offset_y, rows[:, 1]


def test_refm_output_read_with_blenders_rule_puts_the_feet_on_the_floor(tmp_path, demo_paths):
    from refm_opt.cli import main

    out = tmp_path / "walk.bvh"
    glb = tmp_path / "walk.glb"
    for path in (out, glb):
        assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(path), "--frames", "0:60"]) == 0
    offset_y, root_y = _blender_import_root_heights(out.read_text())
    assert offset_y > 0.5  # the rest hips height: the file is not of the zero-offset kind
    from refm_opt.io.loaders import load_clip

    twin = load_clip(glb)
    np.testing.assert_allclose(root_y, twin.motion.root_translation[:, 1], atol=1e-6)  # metres, the default unit
    clip = read_bvh(out, positions="absolute")
    pos, _ = motion_world(clip.skeleton, clip.motion)
    lowest = pos[:, :, 1].min(axis=1)
    assert -0.02 < lowest.min() and lowest.max() < 0.15  # the feet on the floor, not a rest offset below it
    assert read_bvh(out).positions.convention == "absolute"


def test_a_bvh_target_keeps_its_own_convention(tmp_path, demo_paths):
    from refm_opt.cli import main

    target = _write(tmp_path, BLENDER_STYLE, "t.bvh")
    a = read_bvh(target, units="cm")
    relative_target = tmp_path / "relative_target.bvh"
    write_bvh(relative_target, a.skeleton, a.motion, a.channels, units="cm", positions="relative")
    from refm_opt.io.loaders import load_target

    loaded = load_target(relative_target)
    assert loaded.bvh_positions.convention == "relative"
    from refm_opt.pipeline import motion_file_bytes
    from refm_opt.pipeline import RetargetResult

    result = RetargetResult(a.motion, None, loaded, {})
    written = tmp_path / "written.bvh"
    written.write_bytes(motion_file_bytes(written, result.target, result.motion))
    assert read_bvh(written, units="cm").positions.convention == "relative"
    assert main(["info", str(relative_target)]) == 0


def test_eval_gt_on_a_blender_style_ground_truth_gives_the_known_error(tmp_path, demo_paths, capsys):
    from refm_opt.cli import main

    motion = tmp_path / "motion.bvh"
    assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(motion), "--frames", "0:40"]) == 0
    clip = read_bvh(motion)
    # Ground truth: the same motion 5 cm to the side, written the Blender way (absolute, non-zero root OFFSET).
    from refm_opt.skeleton import Motion

    shifted = Motion(clip.motion.rotations, clip.motion.root_translation + [0.05, 0.0, 0.0], clip.motion.fps)
    gt = tmp_path / "gt.bvh"
    write_bvh(gt, clip.skeleton, shifted, clip.channels, positions="absolute")
    report = tmp_path / "eval.json"
    assert main(["eval", str(motion), "--target", str(demo_paths[1]), "--gt", str(gt), "--json", str(report)]) == 0
    import json

    from refm_opt.io.loaders import load_target
    from refm_opt.mapping.rig_mapping import map_rig
    from refm_opt.rig_measures import rig_height

    target = load_target(demo_paths[1])
    height = rig_height(target.skeleton, map_rig(target.skeleton))
    assert json.loads(report.read_text())["mse"] == pytest.approx(0.05 / height, rel=1e-3)


def test_choose_convention_rejects_unknown_request(demo_clip):
    with pytest.raises(ValueError, match="auto, absolute, relative"):
        choose_convention(demo_clip.skeleton, demo_clip.motion.rotations, np.zeros((1, 1, 3)), np.zeros(1, int),
                          np.zeros((1, 3), bool), "add")


def test_shared_iclone_clips_keep_their_reading(shared_data):
    """Every iClone clip with the 1.05 m root OFFSET reads relative, bit-identical to the old additive reading; in
    frame 0 (the prepended T-pose) the hips stand 0.99-1.13 m high wherever the feet are on the floor (two climbing
    clips start raised), where the absolute reading would sink the body a metre under the floor."""
    paths = sorted((shared_data / "cmu" / "iclone").glob("*.bvh"))
    assert len(paths) == 61
    offset_clips, raised = 0, []
    for path in paths:
        clip = read_bvh(path)
        if clip.skeleton.offsets[0, 1] < 0.5:
            assert "both conventions read the same" in clip.positions.reason
            continue
        offset_clips += 1
        assert clip.positions.convention == "relative", (path.name, clip.positions.reason)
        relative = read_bvh(path, positions="relative")
        np.testing.assert_array_equal(clip.motion.root_translation, relative.motion.root_translation)
        pos, _ = motion_world(clip.skeleton, clip.motion.frames(0, 1))
        if pos[0, :, 1].min() > 0.15:
            raised.append(path.name)
            continue
        assert 0.99 <= clip.motion.root_translation[0, 1] <= 1.13, path.name
    assert offset_clips == 57
    assert len(raised) <= 3, raised


BLENDER = TEST_DATA / "blender"


def _world_by_name(clip):
    pos, _ = motion_world(clip.skeleton, clip.motion)
    return {n: pos[:, j] for j, n in enumerate(clip.skeleton.names)}


def test_a_real_blender_export_reads_where_blender_put_the_joints():
    """``walk30_blender_export.bvh``: Blender 5.0.1's BVH exporter (Z up, root OFFSET = rest head, absolute
    channels) on the scene that refm wrote as ``walk30_refm.bvh``; both readings agree joint by joint."""
    exported = read_bvh(BLENDER / "walk30_blender_export.bvh")
    assert exported.positions.convention == "absolute" and "+Z up" in exported.positions.reason
    assert exported.skeleton.offsets[0, 2] > 0.8  # the rest hips height: not a zero-offset file
    ours = _world_by_name(read_bvh(BLENDER / "walk30_refm.bvh"))
    theirs = _world_by_name(exported)
    common = sorted(set(ours) & set(theirs))
    assert len(common) == 65
    for name in common:
        x, y, z = theirs[name].T
        np.testing.assert_allclose(np.stack([x, z, -y], 1), ours[name], atol=1e-4, err_msg=name)  # Blender Z up -> Y up
    relative = _world_by_name(read_bvh(BLENDER / "walk30_blender_export.bvh", positions="relative"))
    assert np.abs(relative["mixamorig:Hips"][:, 2] - theirs["mixamorig:Hips"][:, 2]).min() > 0.8  # the old misreading


def test_blenders_importer_reads_refm_output_where_refm_put_it():
    """``walk30_refm_in_blender.json``: the joint heads Blender 5.0.1's BVH importer gives for ``walk30_refm.bvh``
    (written by refm, absolute convention), per frame, in the file's Y-up axes."""
    import json

    blender = json.loads((BLENDER / "walk30_refm_in_blender.json").read_text())
    ours = _world_by_name(read_bvh(BLENDER / "walk30_refm.bvh"))
    frames = sorted(blender, key=int)
    assert len(frames) == 30
    for name in blender[frames[0]]:
        heads = np.array([blender[f][name] for f in frames])
        np.testing.assert_allclose(heads, ours[name], atol=1e-4, err_msg=name)
    feet = np.array([[blender[f][n][1] for n in blender[f] if "Foot" in n or "Toe" in n] for f in frames])
    assert -0.02 < feet.min() < 0.15  # on the floor in Blender, not a rest offset under it
