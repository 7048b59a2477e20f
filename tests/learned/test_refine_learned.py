"""--refine learned: the direct refinement's loop with a field as the provider, and the checks that refuse
a field trained for another encoder, energy revision or energy weights, or none installed."""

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
    with pytest.raises(InputError, match="no trained refinement field is installed"):
        refine_learned(pair, motion, options, tmp_path / "none")
