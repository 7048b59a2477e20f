"""The packaged semantic encoder: small, traceable, and E_sem and Sem_sim on by default."""

import json

import numpy as np
import pytest

from learned.shipped import shipped_encoder_path
from refm_opt.energy.config import EnergyConfig
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.refine_direct import refine_direct
from refm_opt.skeleton import Motion


@pytest.fixture(scope="module")
def model():
    from learned.semantic import shipped_semantic_model

    return shipped_semantic_model()


def test_checkpoint_is_small_and_says_what_it_was_trained_on():
    path = shipped_encoder_path()
    weights = path.with_name(path.name + ".safetensors")
    assert weights.stat().st_size <= 5 * 2**20
    meta = json.loads(path.with_name(path.name + ".json").read_text())
    assert len(meta["training"]["manifest_hash"]) == 64 and meta["training"]["window_frames"] == 60
    assert meta["encoder"]["layers"] == 4 and meta["encoder"]["hidden"] == 128 and meta["encoder"]["embed_dim"] == 128


def test_sem_sim_tells_the_same_motion_from_a_frozen_pose(model, demo_clip, demo_target):
    from evaluation.motion_metrics import semantic_similarity

    result = retarget(demo_clip, demo_target, RetargetOptions())
    src, tgt = result.pair.source, result.pair.target
    source = (src.skeleton, src.mapping, src.motion)
    same = semantic_similarity(model, source, (tgt.skeleton, tgt.mapping, result.motion))
    m = result.motion
    frozen = Motion(np.repeat(m.rotations[:1], m.num_frames, 0), np.repeat(m.root_translation[:1], m.num_frames, 0), m.fps)
    other = semantic_similarity(model, source, (tgt.skeleton, tgt.mapping, frozen))
    assert same > 0.95 and other < same - 0.2


def test_direct_refinement_uses_e_sem_by_default(demo_clip, demo_target):
    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:30"))
    _, report = refine_direct(result.pair, result.motion)
    energy = report["energy"]
    assert energy["sem"].startswith("on") and energy["weights"]["sem"] == EnergyConfig().sem > 0
    assert "sem" in energy["terms"]["initial"] and 0.0 <= energy["terms"]["initial"]["sem"] < 0.1
    assert all(b <= a for a, b in zip(energy["history"], energy["history"][1:]))


def test_a_long_clip_is_embedded_in_window_batches_with_the_same_result(model, demo_clip, monkeypatch):
    import learned.semantic as semantic

    from refm_opt.mapping.rig_mapping import map_rig

    sk = demo_clip.skeleton
    mapping = map_rig(sk)
    whole = model.embed(sk, mapping, demo_clip.motion)
    assert whole.shape[0] >= 3
    monkeypatch.setattr(semantic, "EMBED_BATCH", 2)
    np.testing.assert_allclose(model.embed(sk, mapping, demo_clip.motion), whole, rtol=0, atol=1e-6)
