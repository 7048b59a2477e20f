"""Typed input errors: callers branch on the type, never on the message."""

import pytest

from refm_opt.errors import InputError, NoAnimationError, NoSkinnedMeshError
from refm_opt.io.gltf_read import read_gltf_character
from refm_opt.io.loaders import load_clip


def test_with_path_keeps_the_error_type():
    err = NoAnimationError("the file has no animation").with_path("a.glb")
    assert type(err) is NoAnimationError and str(err) == "a.glb: the file has no animation"
    assert isinstance(err, InputError)


def test_a_character_read_as_a_clip_says_it_has_no_animation(demo_paths):
    with pytest.raises(NoAnimationError, match="no animation"):
        load_clip(demo_paths[1])


def test_a_skeleton_read_as_a_character_says_it_has_no_skinned_mesh(tmp_path, demo_paths):
    from refm_opt.io.gltf_write import glb_bytes
    from refm_opt.io.loaders import load_target

    target = load_target(demo_paths[1])
    bare = tmp_path / "bare.glb"
    bare.write_bytes(glb_bytes(target.skeleton, None, None))
    with pytest.raises(NoSkinnedMeshError):
        read_gltf_character(bare)
    assert load_target(bare).character is None
