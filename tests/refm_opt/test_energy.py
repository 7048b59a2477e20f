"""CasADi energy terms against their NumPy twins and central differences."""

import numpy as np
import pytest

from refm_opt import quaternion as quat
from refm_opt.energy.functions import build_energy
from refm_opt.energy.terms import clip_matrix, init_numpy, kappa_numpy, smooth_numpy
from refm_opt.errors import InputError
from refm_opt.io.config_file import read_retarget_config
from refm_opt.mapping.rig_mapping import map_rig


@pytest.fixture(scope="module")
def setup(demo_target):
    sk = demo_target.skeleton
    m = map_rig(sk)
    rng = np.random.default_rng(7)
    T = 12
    base = np.broadcast_to(sk.rest_rotations, (T, sk.num_joints, 4))
    rot0 = quat.normalize(base + 0.05 * rng.normal(size=base.shape))
    rot = quat.normalize(rot0 + 0.02 * rng.normal(size=base.shape))
    root = np.tile(sk.offsets[0], (T, 1)) + 0.01 * rng.normal(size=(T, 3))
    editable = tuple(m.rig_index(n) for n in ("LeftArm", "LeftForeArm", "RightUpLeg", "RightLeg"))
    curv = tuple(int(j) for j in m.to_rig if j >= 0)
    return sk, rot, rot0, root, editable, curv


def _numpy_total(sk, rot, rot0, root, editable, curv, kappa0, w):
    kappa = kappa_numpy(sk, rot, root, curv, 1 / 60, 1e-8)
    return (w[0] * init_numpy(rot, rot0, editable) + w[1] * smooth_numpy(rot, editable)
            + w[2] * max(0.0, kappa - kappa0)), kappa


def test_terms_match_numpy(setup):
    sk, rot, rot0, root, editable, curv = setup
    f = build_energy(sk, rot.shape[0], editable, curv)
    out = f(clip_matrix(rot), root.T, clip_matrix(rot0), 1.0, [0.1, 0.1, 0.1])
    assert float(out[1]) == pytest.approx(init_numpy(rot, rot0, editable), rel=1e-12)
    assert float(out[2]) == pytest.approx(smooth_numpy(rot, editable), rel=1e-12)
    assert float(out[4]) == pytest.approx(kappa_numpy(sk, rot, root, curv, 1 / 60, 1e-8), rel=1e-10)
    total, _ = _numpy_total(sk, rot, rot0, root, editable, curv, 1.0, [0.1, 0.1, 0.1])
    assert float(out[0]) == pytest.approx(total, rel=1e-10)


def test_gradient_matches_central_differences(setup):
    sk, rot, rot0, root, editable, curv = setup
    T = rot.shape[0]
    f = build_energy(sk, T, editable, curv)
    w = [0.1, 0.1, 0.1]
    kappa0 = 0.5 * kappa_numpy(sk, rot0, root, curv, 1 / 60, 1e-8)  # curvature term active
    grad = np.array(f(clip_matrix(rot), root.T, clip_matrix(rot0), kappa0, w)[5])
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(6):
        t, j, k = rng.integers(T), editable[rng.integers(len(editable))], rng.integers(4)
        plus, minus = rot.copy(), rot.copy()
        plus[t, j, k] += h
        minus[t, j, k] -= h
        fd = (_numpy_total(sk, plus, rot0, root, editable, curv, kappa0, w)[0]
              - _numpy_total(sk, minus, rot0, root, editable, curv, kappa0, w)[0]) / (2 * h)
        assert grad[4 * j + k, t] == pytest.approx(fd, rel=1e-4, abs=1e-7)


def test_energy_is_built_once(setup):
    sk, rot, _, _, editable, curv = setup
    assert build_energy(sk, rot.shape[0], editable, curv) is build_energy(sk, rot.shape[0], editable, curv)


def test_short_clips_have_no_smoothness_or_curvature(setup):
    sk, rot, rot0, root, editable, curv = setup
    f = build_energy(sk, 2, editable, curv)
    out = f(clip_matrix(rot[:2]), root[:2].T, clip_matrix(rot0[:2]), 0.0, [1, 1, 1])
    assert float(out[2]) == 0.0 and float(out[3]) == 0.0


def test_config_from_toml(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[energy]\npen = 1.5\nsmo = 0\n")
    cfg = read_retarget_config(p).refine.energy
    assert cfg.pen == 1.5 and cfg.smo == 0.0 and cfg.init == 0.1
    p.write_text("[energy]\npenalty = 1\n")
    with pytest.raises(InputError, match="unknown energy key"):
        read_retarget_config(p)
