"""Encoder training: a quick run lowers the validation loss, resumes, reuses its cached set; the checkpoint."""

import json

import numpy as np
import pytest

from learned.checkpoint import load_encoder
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


def test_bad_checkpoint_is_named(tmp_path):
    from refm_opt.errors import InputError

    (tmp_path / "enc.json").write_text("{not json")
    (tmp_path / "enc.safetensors").write_bytes(b"\0" * 8)
    with pytest.raises(InputError, match="enc.json"):
        load_encoder(tmp_path / "enc")
    with pytest.raises(InputError, match="missing"):
        load_encoder(tmp_path / "absent")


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
