"""A few shared clips of both CMU subsets onto generated and Quaternius characters (needs the shared data).

The full sweep (every clip onto every character) is ``python -m evaluation.retarget_all``.
"""

import numpy as np
import pytest

from refm_opt.io.loaders import load_clip, load_target
from refm_opt.kinematics import motion_world
from refm_opt.pipeline import RetargetOptions, retarget


@pytest.mark.parametrize("clip_rel", ["cmu/iclone/005_01.bvh", "cmu/subject131/131_02.bvh"])
@pytest.mark.parametrize("target_rel", ["characters/quaternius/Superhero_Male_FullBody.gltf", "preset:toddler"])
def test_shared_clip_onto_character(shared_data, tmp_path, clip_rel, target_rel):
    clip = load_clip(shared_data / clip_rel)
    if target_rel.startswith("preset:"):
        from refm_opt.characters.mpfb2 import preset_character
        from refm_opt.io.gltf_write import write_glb

        ch = preset_character(shared_data / "mpfb2", target_rel.split(":")[1])
        path = tmp_path / "t.glb"
        write_glb(path, ch.skeleton, ch)
        target = load_target(path)
    else:
        target = load_target(shared_data / target_rel)
    result = retarget(clip, target, RetargetOptions(frames="0:600"))
    pos, _ = motion_world(target.skeleton, result.motion)
    assert np.isfinite(pos).all()
    # Feet stay near the floor: the lowest joint over the clip is within 15 cm of y = 0.
    assert abs(pos[:, :, 1].min()) < 0.15
    assert pos[:, :, 1].max() < target.character.vertices[:, 1].max() * 1.6
