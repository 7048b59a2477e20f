"""The ``refm`` command line end to end, and its handling of bad input."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from refm_opt.cli import main
from bvh_samples import SMALL


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "refm_opt.cli", *args], capture_output=True, text=True)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_demo_writes_bvh_and_glb_and_info_shows_target(tmp_path):
    res = run_cli("demo", "-o", str(tmp_path / "demo"))
    assert res.returncode == 0, res.stderr
    bvh, glb = tmp_path / "demo" / "walk_on_average.bvh", tmp_path / "demo" / "walk_on_average.glb"
    assert bvh.is_file() and glb.is_file() and str((tmp_path / "demo").resolve()) in res.stdout
    assert "Pen strict" in res.stdout and (tmp_path / "demo" / "walk_on_average.json").is_file()
    # The learned row, with the packaged field (the learned package is installed with the project).
    assert "ik+learned" in res.stdout and (tmp_path / "demo" / "walk_on_average_ik_learned.json").is_file()
    for path in (bvh, glb):
        info = run_cli("info", str(path), "--json")
        assert info.returncode == 0, info.stderr
        data = json.loads(info.stdout)
        assert data["joints"] == 65 and data["root"] == "mixamorig:Hips" and data["frames"] == 171
        assert data["mapping"]["scheme"] == "mixamo" and data["mapping"]["mapped"] == 65
    text = run_cli("info", str(glb))
    assert "13380 vertices" in text.stdout and "65/65" in text.stdout


def test_retarget_report_keys(tmp_path, demo_paths):
    out, rep = tmp_path / "o.glb", tmp_path / "r.json"
    code = main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(out),
                 "--fps", "30", "--frames", "10:70", "--report", str(rep)])
    assert code == 0 and out.is_file()
    report = json.loads(rep.read_text())
    for key in ("source", "target", "init", "refine", "frames", "fps", "wall_time_s", "mapping"):
        assert key in report
    assert report["frames"] == 30 and report["fps"] == 30.0
    assert {"mapped", "missing", "extra"} <= set(report["mapping"])
    assert report["mapping"]["mapped"]["LeftArm"] == ["CC_Base_L_Upperarm", "mixamorig:LeftArm"]


def test_fast_report_metrics_leave_the_mesh_metrics_out(tmp_path, demo_paths):
    out, rep = tmp_path / "o.bvh", tmp_path / "r.json"
    args = ["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(out), "--frames", "0:30",
            "--report", str(rep)]
    assert main(args + ["--report-metrics", "fast"]) == 0
    fast = json.loads(rep.read_text())["metrics"]["final"]
    assert "pen_strict" not in fast and fast["floor_pen"] is None and fast["curv"] > 0 and fast["sem_sim"] > 0.5
    assert main(args) == 0
    full = json.loads(rep.read_text())["metrics"]["final"]
    assert full["pen_strict"] >= 0 and {k: full[k] for k in fast if k != "floor_pen"} == {
        k: v for k, v in fast.items() if k != "floor_pen"}


def test_retarget_says_the_motions_length_apart_from_the_time_taken(tmp_path, cmu131_path, demo_paths, capsys):
    out = tmp_path / "on_cmu.bvh"
    assert main(["retarget", str(demo_paths[0]), "--target", str(cmu131_path), "-o", str(out), "--frames", "0:30"]) == 0
    assert f"wrote {out}: 30 frames at 60 fps (0.50 s of motion; copy in " in capsys.readouterr().out


def test_bvh_target_keeps_its_layout_and_unit(tmp_path, cmu131_path, demo_paths):
    out = tmp_path / "on_cmu.bvh"
    assert main(["retarget", str(demo_paths[0]), "--target", str(cmu131_path), "-o", str(out)]) == 0
    text = out.read_text()
    assert "JOINT LeftCollar" in text and "Zrotation Xrotation Yrotation" in text


def _bad_bvh(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _zero_length_leg(tmp_path: Path, demo_paths) -> Path:
    text = demo_paths[0].read_text()
    # CC_Base_L_Calf sits at the thigh's origin: the thigh has no length.
    start = text.index("JOINT CC_Base_L_Calf")
    off = text.index("OFFSET", start)
    end = text.index("\n", off)
    return _bad_bvh(tmp_path, "zero_leg.bvh", text[:off] + "OFFSET 0 0 0" + text[end:])


BAD_SOURCES = {
    "truncated": lambda tmp, demo: _bad_bvh(tmp, "t.bvh", demo[0].read_text()[:5000]),
    "nan": lambda tmp, demo: _bad_bvh(tmp, "n.bvh", SMALL.replace("0.6 0 0", "nan 0 0")),
    "empty": lambda tmp, demo: _bad_bvh(tmp, "e.bvh", SMALL.replace("Frames: 3", "Frames: 0")),
    "unknown_joints": lambda tmp, demo: _bad_bvh(tmp, "u.bvh", SMALL),
    "zero_length_bone": _zero_length_leg,
    "not_bvh": lambda tmp, demo: _bad_bvh(tmp, "x.obj", "binary"),
    "not_fbx": lambda tmp, demo: _bad_bvh(tmp, "x.fbx", "binary"),
}
MESSAGES = {
    "truncated": "truncated", "nan": "not finite", "empty": "empty clip", "unknown_joints": "cannot map",
    "zero_length_bone": "zero-length bone", "not_bvh": "unsupported motion format",
    "not_fbx": "line 1: not a readable FBX file: not an FBX file",
}


@pytest.mark.parametrize("case", sorted(BAD_SOURCES))
def test_bad_source_fails_cleanly(tmp_path, demo_paths, case):
    src = BAD_SOURCES[case](tmp_path, demo_paths)
    before = digest(src)
    out = tmp_path / "out" / "result.glb"
    res = run_cli("retarget", str(src), "--target", str(demo_paths[1]), "-o", str(out), "--report",
                  str(tmp_path / "out" / "r.json"))
    assert res.returncode == 2
    assert str(src) in res.stderr and MESSAGES[case] in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists() and not (tmp_path / "out" / "r.json").exists()
    assert not any((tmp_path / "out").glob("*")) if (tmp_path / "out").exists() else True
    assert digest(src) == before


def test_bad_target_fails_cleanly(tmp_path, demo_paths):
    import trimesh

    static = tmp_path / "static.glb"
    trimesh.creation.icosphere().export(static)
    out = tmp_path / "o.bvh"
    res = run_cli("retarget", str(demo_paths[0]), "--target", str(static), "-o", str(out))
    assert res.returncode == 2 and "no skin" in res.stderr and str(static) in res.stderr
    assert not out.exists()


def test_refuses_to_overwrite_input(tmp_path, demo_paths):
    src = tmp_path / "clip.bvh"
    src.write_bytes(demo_paths[0].read_bytes())
    before = digest(src)
    res = run_cli("retarget", str(src), "--target", str(demo_paths[1]), "-o", str(src))
    assert res.returncode == 2 and "overwrite an input" in res.stderr
    assert digest(src) == before


def test_existing_output_survives_a_failed_run(tmp_path, demo_paths):
    out = tmp_path / "keep.bvh"
    out.write_text("previous result")
    bad = _bad_bvh(tmp_path, "n.bvh", SMALL.replace("0.6 0 0", "nan 0 0"))
    assert main(["retarget", str(bad), "--target", str(demo_paths[1]), "-o", str(out)]) == 2
    assert out.read_text() == "previous result"


def test_bad_frame_range(tmp_path, demo_paths, capsys):
    code = main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(tmp_path / "o.bvh"),
                 "--frames", "500:600"])
    assert code == 2 and "selects no frame" in capsys.readouterr().err


def test_mismatched_skeleton_is_an_input_error(demo_clip, demo_target):
    from refm_opt.errors import InputError
    from refm_opt.kinematics import motion_world

    with pytest.raises(InputError, match="mismatched skeleton"):
        motion_world(demo_target.skeleton, demo_clip.motion)


def test_eval_command_and_report_metrics(tmp_path, demo_paths):
    out, rep = tmp_path / "o.bvh", tmp_path / "r.json"
    assert main(["retarget", str(demo_paths[0]), "--target", str(demo_paths[1]), "-o", str(out),
                 "--frames", "0:20", "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    for stage in ("init", "final"):
        m = report["metrics"][stage]
        assert {"pen", "pen_strict", "curv", "mse", "sem_sim", "foot_skate", "rest_pen", "rest_pen_strict"} <= set(m)
        assert 0.0 <= m["pen_strict"] <= m["pen"] <= 1.0 and 0.9 < m["sem_sim"] <= 1.0
    js = tmp_path / "m.json"
    res = run_cli("eval", str(out), "--target", str(demo_paths[1]), "--gt", str(out), "--json", str(js))
    assert res.returncode == 0, res.stderr
    metrics = json.loads(js.read_text())
    assert metrics["frames"] == 20 and metrics["mse"] == pytest.approx(0.0, abs=1e-6)
    # The BVH lists the joints in another order and end joints as End Sites: same metrics as the report.
    assert metrics["pen"] == pytest.approx(report["metrics"]["final"]["pen"], abs=0.002)


def test_eval_rejects_mismatched_skeleton(tmp_path, demo_paths, cmu131_path):
    res = run_cli("eval", str(cmu131_path), "--target", str(demo_paths[1]))
    assert res.returncode == 2 and "mismatched skeleton" in res.stderr
