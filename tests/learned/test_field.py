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
from refm_opt.errors import InputError
from refm_opt.solver import SolverConfig, StepContext, gradient_direction, solve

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


def test_a_lockstep_batch_solve_is_each_clip_solved_alone_with_one_call_per_step(rig_and_motion):
    from refm_opt.solver import solve_batch

    rig, noisy = rig_and_motion
    # Toward the smooth clip the noise was added to: a descent direction of E_smo that needs no gradient.
    smooth = noisy.rotations.copy()
    smooth[1:-1] = quat.normalize(noisy.rotations[:-2] + noisy.rotations[1:-1] + noisy.rotations[2:])
    clips = [noisy, Motion(quat.normalize(noisy.rotations + 0.02), noisy.root_translation, noisy.fps)]

    class TowardSmooth:
        needs_gradient = False

        def __call__(self, context):
            return smooth - context.rotations

    calls = []

    def directions(contexts):
        calls.append(len(contexts))
        return [TowardSmooth()(c) for _, c in contexts]

    directions.needs_gradient = False
    config = SolverConfig(steps=3)
    problems = [CountingProblem(rig.skeleton, rig.mapping, m, EnergyConfig(smo=1.0), units="raw") for m in clips]
    together = solve_batch(problems, directions, config)
    assert sum(p.counts[True] for p in problems) == 0
    assert all(r.steps_accepted >= 1 for r in together)
    assert len(calls) == max(r.steps_accepted + (r.stop_reason != "max_steps") for r in together) and calls[0] == 2
    for m, r in zip(clips, together):
        alone = solve(CountingProblem(rig.skeleton, rig.mapping, m, EnergyConfig(smo=1.0), units="raw"),
                      TowardSmooth(), config)
        assert r.step_sizes == alone.step_sizes and r.stop_reason == alone.stop_reason
        np.testing.assert_array_equal(r.motion.rotations, alone.motion.rotations)
    with pytest.raises(InputError, match="no gradient"):
        solve_batch(problems, gradient_direction, config)
