"""refm train-field: the quick run end to end, samples on the descent, resume to the same weights, and a
data-parallel step on two CPU processes (gloo) whose replicas agree."""

import socket

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from learned.checkpoint import load_model
from learned.field.model import FieldConfig, RefinementField
from learned.field.train import FieldTrainConfig, SampleArrays, train_field
from refm_opt.cli import main

TINY = FieldConfig(blocks=1, hidden=16, heads=2, mlp=32)


def random_samples(n: int = 12, frames: int = 10, seed: int = 0) -> SampleArrays:
    g = torch.Generator().manual_seed(seed)
    rot = torch.randn(n, frames, 22, 4, generator=g)
    rot = rot / rot.norm(dim=-1, keepdim=True)
    target = torch.randn(n, frames, 22, 4, generator=g)
    target = target - (target * rot).sum(-1, keepdim=True) * rot
    return SampleArrays(torch.randn(n, frames, 22, 14, generator=g), rot, target, torch.ones(n, frames, dtype=torch.bool),
                        torch.rand(n, 22, generator=g) > 0.3, torch.randn(n, 22, 7, generator=g),
                        torch.randn(n, 128, generator=g), torch.arange(n) % 4)


def test_quick_run_builds_samples_trains_and_writes_the_field(tmp_path, capsys):
    assert main(["train-field", "-o", str(tmp_path), "--quick", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "training states" in out and '"heldout"' in out
    field, meta = load_model(tmp_path / "field", "field", FieldConfig, RefinementField)
    assert meta["samples"]["manifest"]["sample"]["states"] == 4 and meta["training"]["epochs"] == 3
    sets = sorted((tmp_path / "samples").glob("*.npz"))
    assert len(sets) == 6
    one = np.load(sets[0])
    # Targets are step directions: tangent to the state's rotations, the largest change 1 (max-normalised).
    assert np.abs(np.sum(one["targets"] * one["rotations"], axis=-1)).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(one["targets"], axis=-1).max(axis=(1, 2)), 1.0, atol=1e-5)
    # The states are a descent: each differs from the one before.
    assert all(np.abs(one["rotations"][k + 1] - one["rotations"][k]).max() > 1e-4 for k in range(len(one["steps"]) - 1))


def test_resumed_training_gives_the_weights_of_an_uninterrupted_run(tmp_path):
    data, heldout = random_samples(), random_samples(4, seed=1)
    _, straight = train_field(data, heldout, tmp_path / "a", TINY, FieldTrainConfig(epochs=2, batch=4), progress=False)
    train_field(data, heldout, tmp_path / "b", TINY, FieldTrainConfig(epochs=1, batch=4), progress=False)
    summary, resumed = train_field(data, heldout, tmp_path / "b", TINY, FieldTrainConfig(epochs=2, batch=4),
                                   progress=False)
    assert [h["epoch"] for h in summary["history"]] == [1, 2]
    for (name, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=name)


def _ddp_rank(rank: int, port: int, out: str) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    try:
        _, model = train_field(random_samples(), None, __import__("pathlib").Path(out), TINY,
                               FieldTrainConfig(epochs=1, batch=3), resume=False, progress=False)
        torch.save(model.state_dict(), f"{out}/rank{rank}.pt")
    finally:
        dist.destroy_process_group()


def test_two_process_data_parallel_step_keeps_the_replicas_equal(tmp_path):
    if not dist.is_available():
        pytest.skip("torch.distributed is not available in this torch build")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_rank, args=(port, str(tmp_path)), nprocs=2, join=True)
    a, b = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    torch.manual_seed(FieldTrainConfig().seed)
    start = RefinementField(TINY).state_dict()
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0, msg=name)
    assert any(not torch.equal(a[n], start[n]) for n in a)  # a step was taken


def test_each_clip_gets_its_share_of_the_bodies_in_turn():
    """36 bodies, 12 per clip: three clips cover every body once, each clip has 12 distinct ones and both
    initialisations; with 12 bodies every clip has all of them (the earlier set)."""
    from learned.field.command import _clip_pairs

    bodies = [f"b{i:02d}" for i in range(36)]
    pairs = _clip_pairs(["c0", "c1", "c2", "c3"], bodies, 12)
    assert len(pairs) == 4 * 12 * 2 and [p.seed for p in pairs] == list(range(len(pairs)))
    per_clip = {c: [p.target for p in pairs if p.source == c and p.init == "copy"] for c in ("c0", "c1", "c2", "c3")}
    assert all(len(set(v)) == 12 for v in per_clip.values())
    assert sorted(per_clip["c0"] + per_clip["c1"] + per_clip["c2"]) == bodies and per_clip["c3"] == per_clip["c0"]
    assert all([p.target for p in pairs if p.source == c and p.init == "ik"] == per_clip[c] for c in per_clip)
    assert {p.target for p in _clip_pairs(["c0", "c1"], bodies[:12], 12) if p.source == "c1"} == set(bodies[:12])


def test_flow_samples_point_at_the_capped_optimum_whatever_its_quaternion_signs(tmp_path):
    from learned.field.samples import SampleConfig, _target_direction
    from refm_opt import quaternion as quat
    from refm_opt.cli import demo_files
    from refm_opt.energy.config import EnergyConfig
    from refm_opt.energy.problem import EnergyProblem
    from refm_opt.io.loaders import load_clip, load_target
    from refm_opt.pipeline import RetargetOptions, retarget
    from refm_opt.solver import step_direction

    clip, character = demo_files()
    result = retarget(load_clip(clip), load_target(character), RetargetOptions(frames="0:20"))
    target = result.pair.target
    problem = EnergyProblem(target.skeleton, target.mapping, result.motion, EnergyConfig(sem=0.0, pen=0.0), units="raw")
    rot = problem.project(problem.rot0)
    optimum = quat.normalize(rot + 0.05 * np.random.default_rng(0).normal(size=rot.shape))
    flips = np.where(np.random.default_rng(1).random(rot.shape[:2] + (1,)) < 0.5, -1.0, 1.0)
    config = SampleConfig(target="flow")
    d = _target_direction(problem, rot, None, None, 0, config, "max", optimum)
    np.testing.assert_allclose(_target_direction(problem, rot, None, None, 0, config, "max", optimum * flips), d)
    np.testing.assert_allclose(d, step_direction(problem, rot, optimum - rot, "max")[0])
    assert np.sum(d * (optimum - rot)) > 0


def test_quick_flow_run_trains_on_flow_targets(tmp_path, capsys):
    assert main(["train-field", "-o", str(tmp_path), "--quick", "--jobs", "1", "--target", "flow"]) == 0
    _, meta = load_model(tmp_path / "field", "field", FieldConfig, RefinementField)
    assert meta["samples"]["manifest"]["sample"]["target"] == "flow"
    one = np.load(sorted((tmp_path / "samples").glob("*.npz"))[0])
    assert np.abs(np.sum(one["targets"] * one["rotations"], axis=-1)).max() < 1e-5
