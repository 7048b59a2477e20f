"""E_sem inside the CasADi energy: the Callback against torch and central differences, and in the solver."""

import numpy as np
import pytest
import torch

from learned.encoder import EncoderConfig, SemanticEncoderNet
from learned.semantic import SemanticModel
from refm_opt.energy.functions import build_energy, build_energy_value
from refm_opt.energy.terms import clip_matrix
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.skeleton import Motion
from refm_opt.energy.config import EnergyConfig
from refm_opt.energy.problem import EnergyProblem, editable_joints
from refm_opt.solver import solve


@pytest.fixture(scope="module")
def setup(demo_target):
    torch.manual_seed(0)
    net = SemanticEncoderNet(EncoderConfig(layers=2, hidden=32, heads=2, mlp=64, embed_dim=16, patch_frames=5)).eval()
    for p in net.parameters():
        p.requires_grad_(False)
    sem = SemanticModel(net, window_frames=20, name="test encoder")
    sk = demo_target.skeleton
    mapping = map_rig(sk)
    rng = np.random.default_rng(0)
    T = 30  # at 30 fps: 59 frames at 60 fps, three windows of 20
    rot = np.tile(sk.rest_rotations[None], (T, 1, 1)) + 0.1 * rng.normal(size=(T, sk.num_joints, 4))
    rot /= np.linalg.norm(rot, axis=-1, keepdims=True)
    root = np.stack([np.zeros(T), np.full(T, 0.9), np.linspace(0, 1, T)], 1)
    source = Motion(np.tile(sk.rest_rotations[None], (T, 1, 1)), root, 30.0)
    target = sem.embed(sk, mapping, source).T  # (D, W)
    return sem, sk, mapping, Motion(rot, root, 30.0), target


def _torch_e_sem(sem, sk, mapping, motion, target):
    from learned.features import rig_inputs

    joints, rest = rig_inputs(sk, mapping)
    q = torch.tensor(motion.rotations, dtype=torch.float32, requires_grad=True)
    emb = sem.embed_rotations(sk, joints, rest, q, torch.tensor(motion.root_translation, dtype=torch.float32), motion.fps)
    e = 1 - (emb * torch.tensor(target.T, dtype=torch.float32)).sum() / emb.shape[0]
    e.backward()
    return float(e.detach()), q.grad.double().numpy()


def _functions(sem, sk, mapping, motion):
    cb = sem.embedding_function(sk, mapping, motion.num_frames, motion.fps)
    editable = editable_joints(sk, mapping)
    curv = tuple(int(j) for j in mapping.to_rig if j >= 0)
    key = (sk, motion.num_frames, editable, curv, 1 / 60, 1e-8, cb)
    return cb, build_energy(*key), build_energy_value(*key)


def _args(motion, target):
    Q = clip_matrix(motion.rotations)
    return (Q, motion.root_translation.T, Q, 0.0, [0.0, 0.0, 0.0, 1.0], target)


def test_callback_value_and_gradient_match_torch(setup):
    sem, sk, mapping, motion, target = setup
    cb, f, _ = _functions(sem, sk, mapping, motion)
    assert cb.W == 3 and sem.num_windows(motion.num_frames, motion.fps) == 3
    out = f(*_args(motion, target))
    value, grad = _torch_e_sem(sem, sk, mapping, motion, target)
    assert float(out[6]) == pytest.approx(value, abs=1e-5) and float(out[0]) == pytest.approx(value, abs=1e-5)
    np.testing.assert_allclose(np.array(out[5]), clip_matrix(grad), atol=1e-5)
    assert cb.evaluations["graph_reused"] >= 1  # the reverse pass reused the forward graph


def test_a_value_with_no_gradient_to_follow_builds_no_graph_and_is_the_same(setup):
    """``keep_graphs`` False (set by ``EnergyProblem.evaluate``): the same E_sem, no autograd graph kept, and a
    gradient asked for afterwards still builds its own."""
    sem, sk, mapping, motion, target = setup
    cb, f, value = _functions(sem, sk, mapping, motion)
    moved = Motion(motion.rotations[::-1].copy(), motion.root_translation, motion.fps)  # inputs no graph holds
    built = cb.evaluations["graph_built"]
    cb.keep_graphs = False
    try:
        without = float(value(*_args(moved, target))[5])
    finally:
        cb.keep_graphs = True
    assert cb.evaluations["graph_built"] == built
    assert float(value(*_args(moved, target))[5]) == pytest.approx(without, abs=1e-6)
    assert cb.evaluations["graph_built"] == built + 1
    cb.keep_graphs = False
    try:
        out = f(*_args(moved, target))  # a reverse pass builds the graph it needs whatever the flag
    finally:
        cb.keep_graphs = True
    np.testing.assert_allclose(np.array(out[5]), clip_matrix(_torch_e_sem(sem, sk, mapping, moved, target)[1]),
                               atol=1e-5)


def test_callback_gradient_matches_central_differences(setup):
    sem, sk, mapping, motion, target = setup
    _, f, value = _functions(sem, sk, mapping, motion)
    grad = np.array(f(*_args(motion, target))[5])
    big = np.argsort(np.abs(grad).ravel())[-6:]  # float32 model: check the components well above its noise
    h = 1e-3
    for flat in big:
        row, t = np.unravel_index(flat, grad.shape)
        j, k = divmod(row, 4)
        rots = []
        for sign in (1, -1):
            r = motion.rotations.copy()
            r[t, j, k] += sign * h
            rots.append(float(value(*_args(Motion(r, motion.root_translation, motion.fps), target))[0]))
        fd = (rots[0] - rots[1]) / (2 * h)
        assert grad[row, t] == pytest.approx(fd, rel=0.05, abs=2e-4)


def test_e_sem_in_the_solver_is_one_minus_sem_sim(setup):
    from evaluation.motion_metrics import semantic_similarity

    sem, sk, mapping, motion, target = setup
    cb = sem.embedding_function(sk, mapping, motion.num_frames, motion.fps)
    problem = EnergyProblem(sk, mapping, motion, EnergyConfig(sem=2.0), semantic=cb, sem_target=target, units="raw")
    total, terms, grad = problem.evaluate(problem.rot0)
    source = Motion(np.tile(sk.rest_rotations[None], (motion.num_frames, 1, 1)), motion.root_translation, motion.fps)
    sim = semantic_similarity(sem, (sk, mapping, source), (sk, mapping, motion))
    assert terms["sem"] == pytest.approx(1 - sim, abs=1e-5)
    result = solve(problem)
    assert all(b <= a for a, b in zip(result.energy_history, result.energy_history[1:]))
    assert all("sem" in t for t in result.term_history) and result.energy_history[0] == pytest.approx(total, rel=1e-9)

    class Backwards:  # a provider that needs no gradient: the solve keeps no E_sem graph
        needs_gradient = False

        def __call__(self, ctx):
            return ctx.rotations[::-1] - ctx.rotations

    built = cb.evaluations["graph_built"]
    free = solve(problem, Backwards())
    assert cb.evaluations["graph_built"] == built and free.timings_s["energy_evaluations"] >= 2
