"""Training the refinement field on sample sets (``samples``): masked MSE to the target directions.

The loss of a state: the field's output at the body joints, put in each current rotation's tangent
space, against the target direction scaled to unit RMS, mean squared error over the editable body
joints and frames.
Reported with it: the cosine between predicted and target directions (per state, over the editable
joints, then the mean), on the training sets and on the held-out ones.

Batches are drawn per epoch from a generator seeded by (seed, epoch); after each epoch the weights,
the optimiser and the progress are saved (``resume.pt`` in the output folder), so a run that is
stopped resumes to the same weights as one that was not. With several processes (``torchrun``, the
gloo backend on CPU, NCCL on GPUs) the model is wrapped in ``DistributedDataParallel`` and each rank
takes every ``world``-th batch; rank 0 writes the files. A GPU is used when one is present.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from refm_opt.progress import progress_bar

from learned.checkpoint import save_model, save_resume_state
from learned.field.model import FieldConfig, RefinementField

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FieldTrainConfig:
    """Optimisation settings."""

    epochs: int = 30
    batch: int = 16
    lr: float = 3e-4
    weight_decay: float = 0.01
    seed: int = 0


@dataclass
class SampleArrays:
    """Every state of some sample sets, stacked: N states of W frames (shorter windows padded, ``frames`` masks)."""

    tokens: torch.Tensor  # (N, W, 22, 14)
    rotations: torch.Tensor  # (N, W, 22, 4)
    targets: torch.Tensor  # (N, W, 22, 4)
    frames: torch.Tensor  # (N, W) bool: real frames
    editable: torch.Tensor  # (N, 22) bool
    condition: torch.Tensor  # (N, 22, 7)
    embedding: torch.Tensor  # (N, D)
    steps: torch.Tensor  # (N,) int

    def __len__(self) -> int:
        return self.tokens.shape[0]

    def batch(self, index: np.ndarray, device: torch.device) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(index)
        return {k: getattr(self, k)[idx].to(device) for k in self.__dataclass_fields__}


def load_samples(files: list[Path]) -> SampleArrays:
    """The states of the sample set files, stacked (module notes of ``samples``)."""
    sets = []
    for f in files:  # each file read once and closed
        with np.load(f) as npz:
            sets.append({k: npz[k] for k in npz.files})
    W = max(s["tokens"].shape[1] for s in sets)

    def pad(a: np.ndarray) -> np.ndarray:  # (S, w, ...) -> (S, W, ...), repeating the last frame
        return np.concatenate([a, np.repeat(a[:, -1:], W - a.shape[1], axis=1)], axis=1) if a.shape[1] < W else a

    def stack(key: str, per_state: bool) -> torch.Tensor:
        parts = [pad(s[key]) if per_state else np.broadcast_to(s[key], (s["steps"].size,) + s[key].shape)
                 for s in sets]
        return torch.as_tensor(np.concatenate(parts))

    frames = np.concatenate([np.arange(W)[None].repeat(s["steps"].size, 0) < s["tokens"].shape[1] for s in sets])
    return SampleArrays(stack("tokens", True).float(), stack("rotations", True), stack("targets", True),
                        torch.as_tensor(frames), stack("editable", False), stack("condition", False),
                        torch.as_tensor(np.concatenate([s["embedding"] for s in sets])),
                        torch.as_tensor(np.concatenate([s["steps"] for s in sets])))


def tangent(pred: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """``pred - <pred, q> q`` for (..., 4) predictions at unit quaternions ``rotations``."""
    return pred - torch.sum(pred * rotations, dim=-1, keepdim=True) * rotations


def loss_and_cosine(model: torch.nn.Module, b: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Masked MSE (scalar) and the cosine (B,) between predicted and target directions of a batch.

    Each state's target is scaled to unit RMS over its editable entries first: the solver normalises
    whatever direction it gets, so only the direction matters, and a field that answers zero scores 1.
    """
    pred = tangent(model(b["tokens"], b["condition"], b["embedding"], b["steps"]), b["rotations"])
    mask = (b["frames"][:, :, None] & b["editable"][:, None, :]).to(pred.dtype)[..., None]  # (B, W, 22, 1)
    count = torch.clamp(mask.sum(dim=(1, 2, 3)) * 4, min=1.0)  # (B,) masked entries
    rms = torch.sqrt(torch.sum(mask * b["targets"] ** 2, dim=(1, 2, 3)) / count)
    target = b["targets"] / torch.clamp(rms, min=1e-12)[:, None, None, None]
    err = torch.sum(mask * (pred - target) ** 2) / count.sum()
    p, t = (pred * mask).flatten(1), (target * mask).flatten(1)
    cos = torch.sum(p * t, 1) / torch.clamp(torch.linalg.norm(p, dim=1) * torch.linalg.norm(t, dim=1), min=1e-12)
    return err, cos


def evaluate(model: torch.nn.Module, data: SampleArrays, device: torch.device, batch: int = 64) -> dict:
    """Mean loss and cosine over ``data`` (no gradient)."""
    model.eval()
    losses, cosines = [], []
    with torch.no_grad():
        for a in range(0, len(data), batch):
            err, cos = loss_and_cosine(model, data.batch(np.arange(a, min(a + batch, len(data))), device))
            losses.append(float(err) * min(batch, len(data) - a))
            cosines.append(cos.cpu())
    model.train()
    return {"loss": sum(losses) / max(len(data), 1), "cosine": float(torch.cat(cosines).mean()) if cosines else None}


def _world() -> tuple[int, int]:
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def train_field(train: SampleArrays, heldout: SampleArrays | None, out: Path, field_config: FieldConfig,
                config: FieldTrainConfig = FieldTrainConfig(), meta: dict | None = None, resume: bool = True,
                progress: bool = True) -> tuple[dict, RefinementField]:
    """Train (or resume) a field; writes ``out/field.safetensors`` + ``.json`` and ``out/resume.pt``; the summary
    and the trained model."""
    rank, world = _world()
    device = torch.device("cuda", torch.cuda.current_device()) if torch.cuda.is_available() else torch.device("cpu")
    torch.manual_seed(config.seed)
    model = RefinementField(field_config).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    done, history = 0, []
    state_path = out / "resume.pt"
    if resume and state_path.is_file():
        state = torch.load(state_path, map_location=device, weights_only=False)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        done, history = state["progress"]["epochs_done"], state["progress"]["history"]
        log.info("resuming %s after epoch %d", out, done)
    step_model = model
    if world > 1:
        step_model = torch.nn.parallel.DistributedDataParallel(model)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bar = progress_bar(total=config.epochs, initial=done, desc="train field", unit="epoch",
                       disable=not progress or rank != 0)
    try:
        for epoch in range(done, config.epochs):
            order = np.random.default_rng([config.seed, epoch]).permutation(len(train))
            batches = [order[a:a + config.batch] for a in range(0, len(order), config.batch)]
            batches = batches[rank::world][:len(batches) // world] if world > 1 else batches
            total = 0.0
            for index in batches:
                err, _ = loss_and_cosine(step_model, train.batch(index, device))
                optimiser.zero_grad()
                err.backward()
                optimiser.step()
                total += float(err.detach())
            row = {"epoch": epoch + 1, "train_loss": total / max(len(batches), 1)}
            if heldout is not None and len(heldout):
                row.update({f"heldout_{k}": v for k, v in evaluate(model, heldout, device).items()})
            history.append(row)
            if rank == 0:
                save_resume_state(state_path, {"model": model.state_dict(), "optimiser": optimiser.state_dict(),
                                               "progress": {"epochs_done": epoch + 1, "history": history},
                                               "field": field_config.to_dict()})
            bar.update()
            bar.set_postfix(loss=f"{row['train_loss']:.4f}")
    finally:
        bar.close()
    summary = {"epochs": config.epochs, "history": history, "train_states": len(train),
               "heldout_states": 0 if heldout is None else len(heldout),
               "train": evaluate(model, train, device), "heldout": None if heldout is None else evaluate(model, heldout, device),
               "seconds": time.perf_counter() - t0, "optimisation": asdict(config)}
    if rank == 0:
        save_model(out / "field", model, {**(meta or {}), "training": summary}, "field")
    return summary, model
