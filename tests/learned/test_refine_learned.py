"""--refine learned: the direct refinement's loop with a field as the provider, the checks that refuse
a field trained for another encoder, energy revision or energy weights, or none installed, and the CLI's
--field."""

import json
from dataclasses import replace

import numpy as np
import pytest

from field_files import save_tiny_field as _field
from learned.field.refine import refine_learned
from refm_opt.energy.config import EnergyConfig
from refm_opt.errors import InputError
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.plugins import registry


@pytest.fixture(scope="module")
def initial(demo_clip, demo_target):
    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:40"))
    return result.pair, result.motion


def test_learned_refinement_never_raises_the_energy(initial, tmp_path):
    pair, motion = initial
    path = _field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    out, report = refine_learned(pair, motion, RetargetOptions(refine="learned"), path)
    energy = report["energy"]
    assert energy["field"]["forwards"] >= 1
    history = energy["history"]
    assert all(b <= a for a, b in zip(history, history[1:]))
    editable = np.any(out.rotations != motion.rotations, axis=(0, 2))
    assert not editable[0]  # the root (not editable) is the initial motion's, bit for bit


def test_a_field_for_another_encoder_or_energy_is_refused(initial, tmp_path, monkeypatch):
    pair, motion = initial
    options = RetargetOptions(refine="learned")
    with pytest.raises(InputError, match="another semantic encoder"):
        refine_learned(pair, motion, options, _field(tmp_path / "a", "0" * 64))
    other = replace(EnergyConfig(), pen=EnergyConfig().pen * 2)
    with pytest.raises(InputError, match="imitates the energy weights"):
        refine_learned(pair, motion, options, _field(tmp_path / "b", registry().versions.get("semantic_encoder"), other))
    with pytest.raises(InputError, match="imitates energy revision 1"):
        refine_learned(pair, motion, options,
                       _field(tmp_path / "c", registry().versions.get("semantic_encoder"), revision=1))
    with pytest.raises(InputError, match="no refinement field here"):
        refine_learned(pair, motion, options, tmp_path / "none")
    monkeypatch.setattr("learned.shipped.shipped_field_path", lambda: tmp_path / "none")
    with pytest.raises(InputError, match="no trained refinement field is installed"):
        refine_learned(pair, motion, options)


def test_the_cli_refines_with_the_field_it_is_given(tmp_path, demo_paths, capsys):
    """``refm retarget --field``: that field, named with or without its suffix; a clear refusal without a learned
    refinement or without the field's files, and no output written then."""
    from refm_opt.cli import EXIT_BAD_INPUT, main

    clip, character = (str(p) for p in demo_paths)
    field = _field(tmp_path / "mine" / "field", registry().versions.get("semantic_encoder"))
    for given in (field, field.with_name("field.safetensors")):
        report = tmp_path / "report.json"
        assert main(["retarget", clip, "--target", character, "-o", str(tmp_path / "out.bvh"), "--frames", "0:30",
                     "--refine", "learned", "--field", str(given), "--report", str(report)]) == 0
        assert json.loads(report.read_text())["energy"]["field"]["path"] == str(field)
    for refine, given, message in (("direct", field, "--field is the learned refinement's field"),
                                   ("learned", tmp_path / "missing", "no refinement field here")):
        out = tmp_path / f"{refine}.bvh"
        assert main(["retarget", clip, "--target", character, "-o", str(out), "--refine", refine,
                     "--field", str(given)]) == EXIT_BAD_INPUT
        assert message in capsys.readouterr().err and not out.exists()


def test_learned_then_direct_steps_end_no_higher_than_the_learned_ones(initial, tmp_path):
    pair, motion = initial
    path = _field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    _, learned = refine_learned(pair, motion, RetargetOptions(refine="learned"), path)
    _, both = refine_learned(pair, motion, RetargetOptions(refine="learned+direct"), path, with_direct=True)
    history = both["energy"]["history"]
    assert all(b <= a for a, b in zip(history, history[1:]))
    assert history[-1] <= learned["energy"]["history"][-1] + 1e-12
    assert both["energy"]["stop_reason"].startswith("learned: ") and "; direct: " in both["energy"]["stop_reason"]


def test_a_batched_refinement_gives_each_clip_its_own_refinement(initial, tmp_path):
    from evaluation.runtime_scaling import clip_piece
    from learned.field.refine import refine_learned_batch
    from refm_opt import quaternion as quat
    from refm_opt.config import RetargetConfig
    from refm_opt.refine_direct import DirectConfig
    from refm_opt.skeleton import Motion

    pair, motion = initial
    path = _field(tmp_path / "field", registry().versions.get("semantic_encoder"))
    # The same energy as the single-clip refinement's one window (E_pen, E_sem, contact hold), the same solve;
    # steps down to 1e-4, where the tiny field's direction still descends, so that the clips take some.
    solver = replace(DirectConfig().solver, min_step_without_slope=1e-4)
    options = RetargetOptions(refine="learned", config=replace(RetargetConfig(), refine=DirectConfig(jobs=1, solver=solver)))
    noisy = quat.normalize(motion.rotations + 0.01 * np.random.default_rng(3).normal(size=motion.rotations.shape))
    other = Motion(noisy, motion.root_translation, motion.fps, motion.joint_translations)
    # one length: no padding; with the packaged encoder the noisy clip steps and the clean one does not,
    # so the batch must also keep a clip that takes no step where it was
    clips = [clip_piece(pair, other, 0, 40), clip_piece(pair, motion, 0, 40)]
    together = refine_learned_batch(clips, options, path)
    for (p, m), (out, report) in zip(clips, together):
        alone, alone_report = refine_learned(p, m, options, path)
        # Equal up to float32 rounding: a batch of two runs other kernels than a batch of one.
        assert report["energy"]["history"] == pytest.approx(alone_report["energy"]["history"], rel=1e-5)
        assert report["energy"]["steps_accepted"] == alone_report["energy"]["steps_accepted"]
        np.testing.assert_allclose(out.rotations, alone.rotations, atol=1e-4)
    assert together[0][1]["energy"]["steps_accepted"] >= 1
    with pytest.raises(InputError, match="at most"):
        refine_learned_batch([clip_piece(pair, motion, 0, 40)], replace(options, config=replace(
            options.config, refine=DirectConfig(window_frames=20, overlap_frames=5))), path)
