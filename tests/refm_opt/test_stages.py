"""Named stages: registries for --init and --refine with one signature each."""

import inspect

import pytest

from refm_opt.errors import InputError
from refm_opt.pipeline import INITIALISERS, REFINERS
from refm_opt.stages import StageRegistry


def test_unknown_names_list_the_known_and_names_register_once():
    reg = StageRegistry("--thing")
    reg.register("b")(lambda: 1)
    reg.register("a")(lambda: 2)
    assert reg.names() == ["a", "b"] and "a" in reg and reg["a"]() == 2
    with pytest.raises(InputError, match=r"unknown --thing 'c'; known: a, b"):
        reg["c"]
    with pytest.raises(ValueError, match="twice"):
        reg.register("a")(lambda: 3)


def test_pipeline_stages_share_one_signature_per_kind():
    assert INITIALISERS.names() == ["copy", "ik"] and {"none", "direct"} <= set(REFINERS.names())
    for registry, params in ((INITIALISERS, ["pair", "source", "options"]), (REFINERS, ["pair", "initial", "options"])):
        for name in registry.names():
            assert list(inspect.signature(registry[name]).parameters) == params, name
