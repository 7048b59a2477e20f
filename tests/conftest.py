"""Shared fixtures: seeded randomness, the repo's small data, and the optional shared data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from fixture_files import TEST_DATA

os.environ.setdefault("OMP_NUM_THREADS", "2")
os.environ.setdefault("MKL_NUM_THREADS", "2")

REPO = Path(__file__).resolve().parent.parent


def shared_data_dir() -> Path | None:
    """``$REFM_DATA`` or ``../shared/data`` beside the repository, if it exists."""
    env = os.environ.get("REFM_DATA")
    for cand in ([Path(env)] if env else []) + [REPO.parent / "shared" / "data"]:
        if (cand / "mpfb2").is_dir() and (cand / "cmu").is_dir():
            return cand
    return None


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_dir()
    if path is None:
        pytest.skip("shared data not found: set REFM_DATA to the folder holding cmu/ and mpfb2/ (CI has it)")
    return path


@pytest.fixture(scope="session")
def demo_paths():
    from refm_opt.cli import demo_files

    return demo_files()


@pytest.fixture(scope="session")
def demo_clip(demo_paths):
    from refm_opt.io.loaders import load_clip

    return load_clip(demo_paths[0])


@pytest.fixture(scope="session")
def demo_target(demo_paths):
    from refm_opt.io.loaders import load_target

    return load_target(demo_paths[1])


@pytest.fixture(scope="session")
def cmu131_path() -> Path:
    return TEST_DATA / "cmu_131_03_hop_240.bvh"


@pytest.fixture(scope="module")
def capsules(demo_target):
    """A torso capsule with an arm capsule 10 cm into it, its mapping and a small vertex E_pen term."""
    from refm_opt.energy.vertex_term import VertexPenetrationTerm
    from capsules import body_with_arm

    ch, m, _, _ = body_with_arm(demo_target.skeleton, 0.1)
    return ch, m, VertexPenetrationTerm(ch, m, n_query=60, n_reference=600)
