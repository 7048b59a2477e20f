"""One config tree: read from one TOML file, checked key by key, written into every report."""

import pytest

from refm_opt.config import SCHEMA_VERSION, RetargetConfig, retarget_config
from refm_opt.errors import InputError
from refm_opt.io.config_file import read_retarget_config
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.refine_direct import DEFAULT_STEPS

FULL = """
schema_version = 1
[init.ik]
hands = false
relation_radius = [0.04, 0.1]
[init.ik.contact]
height_fraction = 0.08
[refine]
mask = "all"
window_frames = 120
[refine.solver]
steps = 2
step_sizes = [0, 0.05]
[refine.energy]
pen = 3
[refine.pen]
formulation = "spheres"
"""


def test_every_branch_reads_from_one_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(FULL)
    c = read_retarget_config(path)
    assert not c.init.ik.hands and c.init.ik.contacts and c.init.ik.relation_radius == (0.04, 0.1)
    assert c.init.ik.contact.height_fraction == 0.08 and c.init.ik.contact.speed_fraction == 0.5
    r = c.refine
    assert (r.mask, r.window_frames, r.solver.steps, r.solver.step_sizes) == ("all", 120, 2, (0.0, 0.05))
    assert r.energy.pen == 3.0 and isinstance(r.energy.pen, float) and r.energy.init == 0.1
    assert r.pen.formulation == "spheres" and r.solver.normalise == "max"


def test_earlier_energy_files_keep_working():
    assert retarget_config({"energy": {"pen": 1.5}}).refine.energy.pen == 1.5
    assert retarget_config({"curv": 0.3}).refine.energy.curv == 0.3
    with pytest.raises(InputError, match="both"):
        retarget_config({"energy": {"pen": 1.0}, "refine": {"energy": {"pen": 2.0}}})


@pytest.mark.parametrize("data, match", [
    ({"refine": {"solver": {"stepz": 3}}}, r"unknown refine\.solver key 'stepz'"),
    ({"refine": {"mask": "arms"}}, "unknown --mask 'arms'"),
    ({"refine": {"solver": {"steps": "four"}}}, r"refine\.solver\.steps must be an integer"),
    ({"refine": {"energy": {"pen": -1}}}, "pen must be a non-negative number"),
    ({"refine": {"pen": {"samples": [10]}}}, "samples must be two"),
    ({"init": {"ik": {"hands": 1}}}, r"init\.ik\.hands must be true or false"),
    ({"init": "ik"}, r"\[init\] must be a table"),
    ({"schema_version": 2}, "schema_version 2"),
    ({"refines": {}}, "unknown key 'refines'"),
    ({"refine": {"window_frames": 40, "overlap_frames": 40}}, "overlap_frames < window_frames"),
])
def test_bad_keys_and_values_name_the_key(data, match):
    with pytest.raises(InputError, match=match):
        retarget_config(data, "c.toml")


def test_command_line_overrides_and_the_report_carries_the_tree(demo_clip, demo_target):
    base = retarget_config({"refine": {"solver": {"steps": 2}, "mask": "all"}})
    assert base.with_overrides().refine == base.refine
    over = base.with_overrides(steps=3, mask="limbs_spine")
    assert (over.refine.solver.steps, over.refine.mask) == (3, "limbs_spine")
    report = retarget(demo_clip, demo_target, RetargetOptions(frames="0:5", config=over)).report
    assert report["schema_version"] == SCHEMA_VERSION == report["config"]["schema_version"]
    assert report["config"]["refine"]["mask"] == "limbs_spine" and report["config"]["init"]["ik"]["hands"]
    assert RetargetOptions(config=over).mask == "limbs_spine" and RetargetConfig().refine.solver.steps == DEFAULT_STEPS
