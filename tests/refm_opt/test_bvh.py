from pathlib import Path

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.errors import InputError
from refm_opt.io.bvh import bvh_text, read_bvh, write_bvh
from refm_opt.kinematics import motion_world
from bvh_samples import SMALL
from fixture_files import TEST_DATA

def write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def assert_same_motion(a, b, pos_tol=1e-6, deg_tol=1e-6):
    pa, _ = motion_world(a.skeleton, a.motion)
    pb, _ = motion_world(b.skeleton, b.motion)
    np.testing.assert_allclose(pa, pb, atol=pos_tol)
    assert np.rad2deg(quat.angle_between(a.motion.rotations, b.motion.rotations)).max() < deg_tol


def test_any_channel_order_positions_on_inner_joint_and_end_sites(tmp_path):
    clip = read_bvh(write(tmp_path, SMALL), units="cm")
    assert clip.skeleton.names == ("Hips", "Chest", "Head", "Head_End", "Leg", "Leg_End")
    assert clip.skeleton.is_end.tolist() == [False, False, False, True, False, True]
    assert clip.motion.fps == 30.0
    assert clip.motion.joint_translations is not None
    # Position channels add to the offset; rotation channels apply in the listed order.
    np.testing.assert_allclose(clip.motion.root_translation[0], [0.01, 0.90, 0.02])
    np.testing.assert_allclose(clip.motion.joint_translations[0, 1], [0.005, 0.10, 0.0])
    expected = quat.from_euler(np.deg2rad([5.0, -10.0, 15.0]), "YXZ")
    assert quat.angle_between(clip.motion.rotations[0, 1], expected) < 1e-12


def test_round_trip_small_file_keeps_layout(tmp_path):
    a = read_bvh(write(tmp_path, SMALL), units="cm")
    out = tmp_path / "out.bvh"
    write_bvh(out, a.skeleton, a.motion, a.channels, units="cm")
    b = read_bvh(out, units="cm")
    assert b.channels == a.channels
    assert_same_motion(a, b)


@pytest.mark.parametrize("which", ["demo", "cmu131"])
def test_round_trip_real_files(tmp_path, which, demo_paths, cmu131_path):
    path = demo_paths[0] if which == "demo" else cmu131_path
    a = read_bvh(path)
    out = tmp_path / "rt.bvh"
    write_bvh(out, a.skeleton, a.motion, a.channels, units=a.unit)
    b = read_bvh(out, units=a.unit)
    assert b.skeleton.names == a.skeleton.names
    np.testing.assert_allclose(b.skeleton.offsets, a.skeleton.offsets, atol=1e-8)
    assert_same_motion(a, b)


def test_default_layout_round_trip(tmp_path, demo_paths):
    a = read_bvh(demo_paths[0])
    text = bvh_text(a.skeleton, a.motion)  # ZYX everywhere, metres
    b = read_bvh(write(tmp_path, text), units="m")
    assert_same_motion(a, b)


def test_unit_guess():
    assert read_bvh(TEST_DATA / "cmu_131_03_hop_240.bvh").unit == "in"


def test_demo_clip_unit_is_centimetres(demo_paths):
    clip = read_bvh(demo_paths[0])
    assert clip.unit == "cm"
    pos, _ = motion_world(clip.skeleton, clip.motion)
    assert 1.5 < pos[:, :, 1].max() < 2.0  # a standing adult, in metres


def test_byte_order_mark_and_windows_line_ends_are_read(tmp_path):
    plain = read_bvh(write(tmp_path, SMALL), units="cm")
    path = tmp_path / "bom.bvh"
    path.write_bytes(b"\xef\xbb\xbf" + SMALL.replace("\n", "\r\n").encode())  # as Windows Notepad saves it
    marked = read_bvh(path, units="cm")
    assert marked.skeleton.names == plain.skeleton.names
    assert_same_motion(plain, marked)


BAD_CASES = {
    "truncated_hierarchy": (SMALL[:200], "unexpected end of HIERARCHY"),
    "truncated_motion": (SMALL[: SMALL.rindex("3 92")], "only 2 are present"),
    "nan_value": (SMALL.replace("0.6 0 0", "nan 0 0"), "not finite"),
    "not_a_number": (SMALL.replace("0.6 0 0", "abc 0 0"), "'abc' is not a number"),
    "zero_frames": (SMALL.replace("Frames: 3", "Frames: 0"), "empty clip"),
    "no_motion": (SMALL[: SMALL.index("MOTION")], "no MOTION section"),
    "duplicate_joint": (SMALL.replace("JOINT Leg", "JOINT Head"), "used twice"),
    "unknown_channel": (SMALL.replace("Xrotation Zrotation Yrotation", "Xrotation Zrotation Wrotation"), "unknown channel"),
    "bad_offset": (SMALL.replace("OFFSET 3 -1 0", "OFFSET 3 -1"), "expected a number"),
    "huge_offset": (SMALL.replace("OFFSET 3 -1 0", "OFFSET 3 -1e200 0"), "beyond 1e+09 file units"),
    "wrong_count": (SMALL.replace("1 2 3 4 5 6\n", "1 2 3 4 5\n"), "has 17 values"),
    "huge_frame_time": (SMALL.replace("Frame Time: 0.0333333", "Frame Time: 1e300"), "frame rate must be in"),
    "second_offset": (SMALL.replace("OFFSET 3 -1 0", "OFFSET 3 -1 0\n    OFFSET 3 -1 0"), "second OFFSET (the first on line"),
    "second_channels": (SMALL.replace("CHANNELS 3 Xrotation Zrotation Yrotation",
                                      "CHANNELS 3 Xrotation Zrotation Yrotation\n    CHANNELS 3 Zrotation Xrotation Yrotation"),
                        "second CHANNELS (the first on line"),
    # The same channels, but listed after Chest's own child, so the motion's columns would follow another order.
    "channels_after_child": (SMALL.replace("    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\n", "")
                             .replace("        OFFSET 0 5 0\n      }\n    }\n",
                                      "        OFFSET 0 5 0\n      }\n    }\n"
                                      "    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\n"),
                             "lists its CHANNELS after a child joint"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_bvh_names_file_and_line(tmp_path, case):
    text, message = BAD_CASES[case]
    path = write(tmp_path, text, f"{case}.bvh")
    with pytest.raises(InputError) as err:
        read_bvh(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)
    if case not in ("zero_frames",):
        assert "line" in str(err.value) or case == "no_motion"
