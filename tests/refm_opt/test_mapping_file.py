"""``refm map``: the saved mapping lists every canonical joint and reads back to the same mapping."""

import numpy as np

from refm_opt.cli import main
from refm_opt.io.toml_file import read_toml
from refm_opt.mapping.rig_mapping import map_rig


def test_map_round_trip_and_edit(tmp_path, demo_clip, demo_paths, capsys):
    out = tmp_path / "map.toml"
    assert main(["map", str(demo_paths[0]), "-o", str(out)]) == 0
    text = out.read_text()
    auto = map_rig(demo_clip.skeleton)
    assert len(read_toml(out)["joints"]) == len(auto.mapped)
    commented = [ln for ln in text.splitlines() if ln.startswith("# ")]
    assert len(commented) - 2 == len(auto.missing)  # two header comments, then one commented line per missing joint
    assert '# LeftHandThumb4 = ""   # missing; candidates: "CC_Base_L_Thumb3_End"' in text
    back = map_rig(demo_clip.skeleton, out)
    np.testing.assert_array_equal(back.to_rig, auto.to_rig)
    # An edit takes effect.
    edited = tmp_path / "edited.toml"
    edited.write_text(text.replace('# LeftHandThumb4 = ""', 'LeftHandThumb4 = "CC_Base_L_Thumb3_End"'))
    assert map_rig(demo_clip.skeleton, edited).rig_index("LeftHandThumb4") == demo_clip.skeleton.index["CC_Base_L_Thumb3_End"]
    glb = tmp_path / "out.glb"
    assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(glb), "--frames", "0:5",
                 "--map", str(edited)]) == 0


def test_map_writes_what_it_found_for_a_rig_that_cannot_map(tmp_path, capsys):
    bvh = tmp_path / "odd.bvh"
    bvh.write_text("HIERARCHY\nROOT base\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation "
                   "Xrotation\nJOINT spine_a\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Yrotation Xrotation\nEnd Site\n{\n"
                   "OFFSET 0 10 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n0 0 0 0 0 0 0 0 0\n")
    out = tmp_path / "map.toml"
    assert main(["map", str(bvh), "-o", str(out)]) == 0
    assert read_toml(out)["joints"] == {}
    assert "# Hips = \"\"   # missing; candidates:" in out.read_text()
    assert main(["info", str(bvh)]) == 0
    assert "refm map" in capsys.readouterr().out
