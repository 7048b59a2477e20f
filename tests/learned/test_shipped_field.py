"""The packaged refinement field: small, trained for this code's encoder and energy, and usable by
``--refine learned`` out of the box."""

import json

import numpy as np

from learned.field.refine import check_field, refine_learned
from learned.shipped import shipped_field_path
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.refine_direct import DirectConfig


def test_field_is_small_and_says_what_it_imitates():
    path = shipped_field_path()
    assert path.with_name(path.name + ".safetensors").stat().st_size <= 20 * 2**20
    meta = json.loads(path.with_name(path.name + ".json").read_text())
    check_field(meta, DirectConfig(), path)  # today's encoder, energy revision and weights, or retrain it
    samples = meta["samples"]
    assert samples["train_pairs"] >= 12 * 2 and samples["heldout_pairs"] > 0
    assert samples["manifest"]["sample"]["target"] == "gradient" and meta["training"]["heldout"]["cosine"] is not None


def test_packaged_field_refines_without_raising_the_energy(demo_clip, demo_target):
    result = retarget(demo_clip, demo_target, RetargetOptions(init="ik", frames="0:60"))
    motion, report = refine_learned(result.pair, result.motion, RetargetOptions(init="ik", refine="learned"))
    history = report["energy"]["history"]
    assert report["energy"]["field"]["forwards"] >= 1 and all(b <= a for a, b in zip(history, history[1:]))
    assert np.all(np.isfinite(motion.rotations))
