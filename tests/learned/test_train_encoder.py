"""Encoder training: a quick run lowers the validation loss, resumes, reuses its cached set; the checkpoint."""

import json
from pathlib import Path

import numpy as np
import pytest

from learned.checkpoint import load_encoder
from learned.features import ENCODER_INPUTS
from refm_opt.cli import main


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("encoder")
    assert main(["train-encoder", "--quick", "-o", str(out)]) == 0
    return out


def test_quick_training_lowers_the_validation_loss(quick_run):
    result = json.loads((quick_run / "heldout.json").read_text())
    assert result["best"]["val_loss"] < result["initial_val_loss"]
    assert len(result["history"]) == 8 and result["heldout"]["positive_cos"] is not None
    model, meta = load_encoder(quick_run / "encoder")
    assert meta["best"]["val_loss"] == result["best"]["val_loss"]
    assert meta["training"]["manifest_hash"] and meta["encoder"]["embed_dim"] == 16


def test_rerun_resumes_and_reuses_the_cached_set(quick_run, monkeypatch, capsys):
    import learned.training_set as training_set

    def no_rebuild(*args, **kwargs):
        raise AssertionError("the cached training set was rebuilt")

    monkeypatch.setattr(training_set, "clip_views", no_rebuild)
    before = json.loads((quick_run / "heldout.json").read_text())
    assert main(["train-encoder", "--quick", "-o", str(quick_run)]) == 0
    after = json.loads((quick_run / "heldout.json").read_text())
    assert after["history"] == before["history"]  # all epochs were done: nothing retrained


def test_more_epochs_continue_from_the_resume_state(quick_run, tmp_path):
    import shutil

    out = tmp_path / "more"
    shutil.copytree(quick_run, out)
    assert main(["train-encoder", "--quick", "-o", str(out), "--epochs", "9"]) == 0
    hist = json.loads((out / "heldout.json").read_text())["history"]
    # a different epoch count is a different schedule: the run starts afresh rather than mixing schedules
    assert len(hist) == 9 and [h["epoch"] for h in hist] == list(range(1, 10))


def test_training_options_reach_the_checkpoint(tmp_path):
    out = tmp_path / "options"
    assert main(["train-encoder", "--quick", "-o", str(out), "--epochs", "3", "--temperature", "0.1",
                 "--hard-negatives", "2", "--keep", "best", "--positives", "inside"]) == 0  # the report's loss
    meta = load_encoder(out / "encoder")[1]
    train = meta["training"]["train"]
    assert (train["epochs"], train["temperature"], train["hard_negatives"], train["keep"],
            train["positives"]) == (3, 0.1, 2, "best", "inside")
    history = json.loads((out / "heldout.json").read_text())["history"]
    best = min(history, key=lambda h: h["val_loss"])
    assert meta["best"] == {"epoch": best["epoch"], "val_loss": best["val_loss"]}


def test_by_default_the_last_epoch_is_kept(quick_run):
    meta = load_encoder(quick_run / "encoder")[1]
    history = json.loads((quick_run / "heldout.json").read_text())["history"]
    assert meta["best"] == {"epoch": 8, "val_loss": history[-1]["val_loss"]}  # the last epoch's, whatever its loss


@pytest.mark.parametrize("option, got", [(["--temperature", "0"], "got 0.0, 3, 8, 'last' and 'outside'"),
                                         (["--hard-negatives", "-1"], "got 0.05, -1, 8, 'last' and 'outside'"),
                                         (["--epochs", "0"], "got 0.05, 3, 0, 'last' and 'outside'"),
                                         (["--keep", "first"], "got 0.05, 3, 8, 'first' and 'outside'"),
                                         (["--positives", "both"], "got 0.05, 3, 8, 'last' and 'both'")])
def test_impossible_training_options_are_refused_before_any_work(tmp_path, option, got, capsys):
    out = tmp_path / "refused"
    assert main(["train-encoder", "--quick", "-o", str(out), *option]) == 2
    err = capsys.readouterr().err
    assert "refm: error: train-encoder: need temperature > 0" in err and got in err
    assert not out.exists()


def test_bad_checkpoint_is_named(tmp_path):
    from refm_opt.errors import InputError

    (tmp_path / "enc.json").write_text("{not json")
    (tmp_path / "enc.safetensors").write_bytes(b"\0" * 8)
    with pytest.raises(InputError, match="enc.json"):
        load_encoder(tmp_path / "enc")
    with pytest.raises(InputError, match="missing"):
        load_encoder(tmp_path / "absent")


def test_an_encoder_trained_on_other_inputs_is_refused(quick_run, tmp_path):
    """A checkpoint from before the standard body (no ``inputs`` entry) would give meaningless embeddings."""
    import shutil

    from refm_opt.errors import InputError

    meta = json.loads((quick_run / "encoder.json").read_text())
    assert meta["inputs"] == ENCODER_INPUTS
    shutil.copyfile(quick_run / "encoder.safetensors", tmp_path / "old.safetensors")
    (tmp_path / "old.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "inputs"}))
    with pytest.raises(InputError, match="retrain") as refused:
        load_encoder(tmp_path / "old")
    assert "old.json" in str(refused.value)


def test_clip_split_keeps_each_clip_in_one_split():
    from learned.training_set import TrainingSetConfig, _split_identities

    keys = [(f"clip{c}", w) for c in range(20) for w in range(3)]
    split = _split_identities(keys, TrainingSetConfig())
    by_clip = {}
    for (clip, _), s in zip(keys, split):
        by_clip.setdefault(clip, set()).add(int(s))
    assert all(len(s) == 1 for s in by_clip.values())
    assert set(split.tolist()) == {0, 1, 2}
    assert np.array_equal(split, _split_identities(keys, TrainingSetConfig()))  # seeded


def test_random_characters_are_valid_and_seeded(shared_data):
    from learned.character_pool import character_pool, random_sliders

    a, b = random_sliders(np.random.default_rng(3)), random_sliders(np.random.default_rng(3))
    assert a == b and 0.1 <= a.age <= 1.0 and abs(sum(a.races.values()) - 1.0) < 1e-9
    pool = character_pool(shared_data, random_count=1, presets=False, shipped=False)
    assert list(pool) == ["random_00"] and pool["random_00"].character.num_vertices > 1000


def test_pool_build_writes_the_same_set_as_one_process(tmp_path):
    import shutil

    from learned.plugin import quick_inputs
    from learned.training_set import TrainingSetConfig, build_training_set

    (clip,), chars = quick_inputs()
    clips = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        clips.append(Path(shutil.copy(clip, tmp_path / name / clip.name)))
    config = TrainingSetConfig(window_frames=20, split="window", val_fraction=0.25, test_fraction=0.15)
    one = build_training_set(clips, chars, tmp_path / "one", config, progress=False, workers=1)
    two = build_training_set(clips, chars, tmp_path / "two", config, progress=False, workers=2)
    assert one.manifest_hash == two.manifest_hash
    np.testing.assert_array_equal(one.positions, two.positions)
    np.testing.assert_array_equal(one.identity, two.identity)
    assert one.characters == two.characters and len(list((tmp_path / "two" / "clips").glob("*tmp*"))) == 0


def test_motion_checks_score_right_and_wrong_motions(quick_run, tmp_path):
    from learned.heldout import motion_checks
    from learned.wrong_motions import frozen_arm, mirrored
    from learned.plugin import quick_inputs
    from learned.training_set import TrainingSetConfig, build_training_set

    clips, chars = quick_inputs()
    config = TrainingSetConfig(window_frames=20, split="window", val_fraction=0.25, test_fraction=0.15)
    ts = build_training_set(clips, chars, quick_run / "cache", config, progress=False)
    P = ts.positions[0]
    np.testing.assert_array_equal(mirrored(mirrored(P)), P)
    frozen = frozen_arm(P)
    np.testing.assert_allclose(frozen[0], P[0])
    from learned.features import BODY_JOINTS

    arm, hand = BODY_JOINTS.index("RightArm"), BODY_JOINTS.index("RightHand")
    np.testing.assert_allclose(frozen[:, hand] - frozen[:, arm], np.broadcast_to(P[0, hand] - P[0, arm], (len(P), 3)),
                               atol=1e-6)
    model, _ = load_encoder(quick_run / "encoder")
    checks = motion_checks(model, ts, "train")
    for key in ("copy", "ik", "mirrored", "frozen_arm", "shifted", "retrieval_top1"):
        assert -1.0 <= checks[key] <= 1.0, key
    assert "other_clip" not in checks  # one clip: no other clip to compare with
