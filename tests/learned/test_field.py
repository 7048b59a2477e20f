"""The refinement field: tangent directions only on editable joints, any clip length and batches, the step
index beyond the trained ones, and a learned solve through the solver loop (energy never up, no gradient)."""

import numpy as np
import pytest
import torch

from counting_problem import CountingProblem
from learned.field.inputs import CONDITION_FEATURES, TOKEN_FEATURES, step_tokens, target_descriptor
from learned.field.model import FieldConfig, RefinementField
from learned.field.provider import FieldDirection
from refm_opt import quaternion as quat
from refm_opt.energy.config import EnergyConfig
from refm_opt.energy.problem import editable_joints
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.skeleton import Motion
from refm_opt.solver import SolverConfig, StepContext, solve

TINY = FieldConfig(blocks=2, hidden=32, heads=2, mlp=64)


@pytest.fixture(scope="module")
def rig_and_motion(demo_clip, demo_target):
    result = retarget(demo_clip, demo_target, RetargetOptions(frames="0:30"))
    m = result.motion
    rot = quat.normalize(m.rotations + 0.03 * np.random.default_rng(5).normal(size=m.rotations.shape))
    return result.pair.target, Motion(rot, m.root_translation, m.fps)


@pytest.fixture(scope="module")
def field():
    torch.manual_seed(0)
    return RefinementField(TINY)


def test_directions_are_tangent_and_zero_off_the_editable_joints(rig_and_motion, field):
    rig, motion = rig_and_motion
    descriptor = target_descriptor(rig.character, rig.mapping)
    assert descriptor.condition.shape == (22, CONDITION_FEATURES) and descriptor.shape[:, 1].sum() == pytest.approx(1.0)
    editable = np.zeros(rig.skeleton.num_joints, bool)
    editable[list(editable_joints(rig.skeleton, rig.mapping))] = True
    rotations = quat.normalize(motion.rotations + 0.05)
    context = StepContext(0, rotations, None, motion, rig.skeleton, rig.mapping, editable, np.ones((128, 3)))
    d = FieldDirection(field, descriptor)(context)
    assert d.shape == rotations.shape
    np.testing.assert_allclose(np.sum(d * rotations, axis=-1), 0.0, atol=1e-12)
    assert np.all(d[:, ~editable] == 0) and np.abs(d[:, editable]).max() > 0
    tokens = step_tokens(descriptor, rig.skeleton, motion.rotations, motion.rotations, motion.root_translation,
                         motion.fps, editable)
    assert tokens.shape == (motion.num_frames, 22, TOKEN_FEATURES)
    np.testing.assert_allclose(tokens[..., 9:13].numpy(), np.broadcast_to([1.0, 0, 0, 0], (motion.num_frames, 22, 4)),
                               atol=1e-6)  # no change from the initial motion


def test_any_length_batches_and_step_indices_beyond_the_trained(field):
    torch.manual_seed(1)
    tokens, cond, emb = torch.randn(2, 7, 22, TOKEN_FEATURES), torch.randn(2, 22, CONDITION_FEATURES), torch.randn(2, 128)
    with torch.no_grad():
        both = field(tokens, cond, emb, torch.tensor([0, 1]))
        one = field(tokens[1:], cond[1:], emb[1:], torch.tensor([1]))
        last = field(tokens[:1], cond[:1], emb[:1], torch.tensor([TINY.steps - 1]))
        beyond = field(tokens[:1], cond[:1], emb[:1], torch.tensor([TINY.steps + 5]))
    assert both.shape == (2, 7, 22, 4)
    torch.testing.assert_close(both[1:], one, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(last, beyond)


def test_a_learned_solve_never_raises_the_energy_and_evaluates_no_gradient(rig_and_motion, field):
    rig, motion = rig_and_motion
    provider = FieldDirection(field, target_descriptor(rig.character, rig.mapping))
    problem = CountingProblem(rig.skeleton, rig.mapping, motion, EnergyConfig(smo=1.0), units="raw")
    result = solve(problem, provider, SolverConfig(steps=4))
    assert problem.counts[True] == 0 and problem.counts[False] >= 4
    assert provider.forwards >= 1
    assert all(b <= a for a, b in zip(result.energy_history, result.energy_history[1:]))
    editable = list(editable_joints(rig.skeleton, rig.mapping))
    fixed = np.setdiff1d(np.arange(rig.skeleton.num_joints), editable)
    np.testing.assert_array_equal(result.motion.rotations[:, fixed], motion.rotations[:, fixed])


def test_one_forward_for_many_clips_gives_each_clip_its_own_directions(rig_and_motion, field):
    from learned.field.provider import batch_directions

    rig, motion = rig_and_motion
    descriptor = target_descriptor(rig.character, rig.mapping)
    editable = np.zeros(rig.skeleton.num_joints, bool)
    editable[list(editable_joints(rig.skeleton, rig.mapping))] = True
    contexts = [StepContext(k, quat.normalize(motion.rotations + 0.02 * k), None, motion, rig.skeleton, rig.mapping,
                            editable, None) for k in range(3)]
    together = batch_directions(field, [(descriptor, c) for c in contexts])
    for c, d in zip(contexts, together):
        np.testing.assert_allclose(d, FieldDirection(field, descriptor)(c), atol=1e-6)
