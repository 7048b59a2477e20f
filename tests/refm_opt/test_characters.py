"""MPFB2 character generation (needs the shared data)."""

import numpy as np
import pytest

from refm_opt.characters.macro import MacroSliders, target_weights
from refm_opt.cli import main
from refm_opt.io.gltf_read import read_gltf_character
from refm_opt.mapping.rig_mapping import map_rig


@pytest.fixture(scope="module")
def mpfb2(shared_data):
    return shared_data / "mpfb2"


def test_macro_weights_interpolate(mpfb2):
    w = target_weights(MacroSliders(age=0.5, gender=1.0), mpfb2 / "targets" / "macrodetails")
    assert w["universal-male-young-averagemuscle-averageweight.target.gz"] == pytest.approx(1.0)
    assert w["caucasian-male-young.target.gz"] == pytest.approx(1.0 / 3.0)
    assert not any("female" in k for k in w)
    child = target_weights(MacroSliders(age=0.1875 / 2), mpfb2 / "targets" / "macrodetails")
    assert child["universal-female-baby-averagemuscle-averageweight.target.gz"] == pytest.approx(0.25)
    assert child["universal-female-child-averagemuscle-averageweight.target.gz"] == pytest.approx(0.25)


def test_presets_differ_and_are_valid(mpfb2):
    from refm_opt.characters.mpfb2 import PRESETS, preset_character

    heights, hips = {}, {}
    for name in PRESETS:
        ch = preset_character(mpfb2, name)
        sk = ch.skeleton
        assert sk.num_joints == 65 and ch.num_vertices == 13380
        assert ch.skin_joints.shape[1] == 4
        np.testing.assert_allclose(ch.skin_weights.sum(axis=1), 1.0, atol=1e-9)
        assert ch.vertices[:, 1].min() == pytest.approx(0.0, abs=1e-9)
        m = map_rig(sk)
        assert len(m.mapped) == 65
        heights[name] = ch.vertices[:, 1].max()
        hips[name] = sk.rest_world[0][m.rig_index("Hips"), 1] / heights[name]
    assert heights["toddler"] < 1.0 < heights["child"] < heights["average"] < heights["slim_tall"]
    assert heights["slim_tall"] > 2.0
    assert hips["toddler"] < hips["average"]  # shorter legs relative to height


def test_joints_follow_the_shaped_body(mpfb2):
    from refm_opt.characters.mpfb2 import preset_character

    small, big = preset_character(mpfb2, "child"), preset_character(mpfb2, "muscular")
    ratio_mesh = np.ptp(big.vertices[:, 1]) / np.ptp(small.vertices[:, 1])
    ratio_joints = np.ptp(big.skeleton.rest_world[0][:, 1]) / np.ptp(small.skeleton.rest_world[0][:, 1])
    assert ratio_joints == pytest.approx(ratio_mesh, rel=0.1)


def test_characters_command(tmp_path, shared_data):
    assert main(["characters", "--preset", "heavy", "-o", str(tmp_path), "--data", str(shared_data)]) == 0
    ch = read_gltf_character(tmp_path / "heavy.glb")
    assert ch.skeleton.num_joints == 65 and ch.num_vertices == 13380


def test_characters_command_needs_data(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("REFM_DATA", raising=False)
    assert main(["characters", "--preset", "heavy", "-o", str(tmp_path)]) == 2
    assert "REFM_DATA" in capsys.readouterr().err
