"""Dataset runs: one JSON line per pair, resumable, and a refresh of joint-space metrics."""

import json

import pytest

from evaluation.dataset import Pair, read_rows, refresh_rows, run_pairs
from refm_opt.methods import method_name, method_options
from refm_opt.errors import InputError


def test_run_resumes_and_refresh_recomputes_only_the_named_metric(tmp_path, demo_paths):
    clip, target = (str(p) for p in demo_paths[:2])
    out = tmp_path / "results.jsonl"
    pairs = [Pair(clip, "average", target, "copy")]
    rows = run_pairs(pairs, out, fps=30.0, max_frames=20)
    assert len(rows) == 1 and rows[0]["ok"] and rows[0]["frames"] == 20
    assert run_pairs(pairs, out, fps=30.0, max_frames=20) == rows  # nothing left to run
    stale = dict(rows[0], foot_skate=123.0, pen=-1.0)
    out.write_text(json.dumps(stale) + "\n")
    refreshed = refresh_rows(out, ["foot_skate"], fps=30.0, max_frames=20)
    assert refreshed[0]["foot_skate"] == pytest.approx(rows[0]["foot_skate"], abs=1e-12)
    assert refreshed[0]["pen"] == -1.0  # the other fields stay as they were
    assert read_rows(out) == refreshed
    with pytest.raises(InputError, match="pen"):
        refresh_rows(out, ["pen"])


def test_method_names_carry_init_refine_and_mask():
    copy = method_options("copy")
    assert (copy.init, copy.refine, copy.mask) == ("copy", "none", "limbs_head")
    ik = method_options("ik+direct", frames="0:10", fps=30.0)
    assert (ik.init, ik.refine, ik.mask, ik.frames, ik.fps) == ("ik", "direct", "limbs_head", "0:10", 30.0)
    wide = method_options("copy+direct@all")
    assert (wide.init, wide.refine, wide.mask) == ("copy", "direct", "all")
    free = method_options("ik+direct:free/rest")
    assert (free.init, free.refine, free.align, free.config.refine.contact_hold) == ("ik", "direct", "rest", False)
    assert method_options("ik+direct").config.refine.contact_hold
    for bad in ("jump", "copy+dance", "ik+direct:loose"):
        with pytest.raises(InputError, match="unknown"):
            method_options(bad)


def test_method_name_is_the_inverse_of_method_options():
    for name in ("copy", "ik", "copy+direct", "ik+learned"):
        options = method_options(name)
        assert method_name(options.init, options.refine) == name
    assert method_name("ik", None) == "ik"


def test_unknown_mask_is_a_failed_row(tmp_path, demo_paths):
    clip, target = (str(p) for p in demo_paths[:2])
    rows = run_pairs([Pair(clip, "average", target, "copy+direct@arms")], tmp_path / "r.jsonl", fps=30.0, max_frames=8)
    assert not rows[0]["ok"] and "mask" in rows[0]["error"]


def test_a_run_uses_its_config_and_a_folder_keeps_to_one(tmp_path, demo_paths, monkeypatch):
    from dataclasses import replace

    import evaluation.dataset as dataset
    from evaluation.run_dataset import record_config
    from refm_opt.config import RetargetConfig

    config = RetargetConfig()
    config = replace(config, refine=replace(config.refine, pen=replace(config.refine.pen, rate=20.0)))
    seen = []
    real = dataset.retarget
    monkeypatch.setattr(dataset, "retarget", lambda clip, target, options: seen.append(options) or real(clip, target, options))
    clip, target = (str(p) for p in demo_paths[:2])
    rows = run_pairs([Pair(clip, "average", target, "copy")], tmp_path / "results.jsonl", fps=30.0, max_frames=8,
                     config=config)
    assert rows[0]["ok"] and seen[0].config.refine.pen.rate == 20.0

    record_config(tmp_path / "run", config)
    record_config(tmp_path / "run", config)  # the same settings resume
    assert json.loads((tmp_path / "run" / "config.json").read_text())["refine"]["pen"]["rate"] == 20.0
    with pytest.raises(InputError, match="config.json"):
        record_config(tmp_path / "run", RetargetConfig())
    with pytest.raises(InputError, match="other settings"):  # results without config.json hold the defaults
        record_config(tmp_path, config)
    record_config(tmp_path, RetargetConfig())
