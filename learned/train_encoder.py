"""Supervised contrastive pretraining of the semantic encoder.

Batches take ``identities_per_batch`` training identities and
``views_per_identity`` views of each (other characters or the other
initialisation), so every anchor has positives, and ``hard_negatives``
wrong motions made from them (``wrong_motions``: mirrored, an arm frozen,
0.5 s later), each with a label of its own: negatives of every anchor, so
the encoder learns to ignore the body without calling those the same motion. Adam at ``lr`` with cosine
decay to ``lr_min`` over all steps; after every epoch the validation loss
(a fixed, seeded batch of every validation identity) is measured, the
last epoch's checkpoint is kept (``out/encoder.safetensors`` + ``.json``;
``keep="best"`` keeps the one with the lowest validation loss instead) and
``out/resume.pt`` lets an interrupted run continue where it stopped
(``resume=True``).

Default budget (``TrainConfig()``, 2 cores): 42,680 views of 440
identities (64 CMU clips, 97 views each; 339 train, 41 validation, 60 test),
72 epochs of 11 batches of 128 windows and 128 wrong motions, about 30 s
an epoch (36 minutes), after about 4 minutes of building the set with two
processes (measured on this project's 2-core machine). The defaults are
the packaged encoder's: temperature 0.05, the positives averaged outside
the log (L_out), the last epoch kept; the report's loss is
``TrainConfig(temperature=0.1, hard_negatives=64, keep="best",
positives="inside")``, the encoder packaged before (the README's encoder
section compares them on the held-out body family). ``QUICK``
trains a few steps for tests.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from learned.checkpoint import save_encoder, save_resume_state, state_for_resume
from learned.contrastive import POSITIVES, supervised_contrastive_loss
from learned.encoder import EncoderConfig, SemanticEncoderNet
from learned.features import ENCODER_FPS, ENCODER_INPUTS, standard_body_features
from learned.training_set import TrainingSet
from learned.wrong_motions import hard_negatives

log = logging.getLogger(__name__)


KEEP = ("best", "last")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (Adam 1e-3, cosine to 1e-6, as the report; its loss had temperature 0.1, positives inside)."""

    epochs: int = 72
    identities_per_batch: int = 32
    views_per_identity: int = 4
    lr: float = 1e-3
    lr_min: float = 1e-6
    temperature: float = 0.05
    seed: int = 0
    threads: int = 2
    hard_negatives: int = 128  # wrong motions per batch (``wrong_motions.hard_negatives``), negatives of every anchor
    keep: str = "last"  # the checkpoint kept: "last" (the last epoch's) or "best" (lowest validation loss)
    positives: str = "outside"  # the loss's positives averaged outside the log (L_out) or inside (the report's)

    def __post_init__(self) -> None:
        if not (self.temperature > 0 and self.hard_negatives >= 0 and self.epochs >= 1 and self.keep in KEEP
                and self.positives in POSITIVES):
            raise ValueError(f"need temperature > 0, hard_negatives >= 0, epochs >= 1, keep in {KEEP} and positives "
                             f"in {POSITIVES}, got {self.temperature}, {self.hard_negatives}, {self.epochs}, "
                             f"{self.keep!r} and {self.positives!r}")


QUICK = TrainConfig(epochs=8, identities_per_batch=4, views_per_identity=3, hard_negatives=3)


def batch_tensors(ts: TrainingSet, views: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (B, T, 22, 9) and identity labels (B,) of the given views."""
    P = torch.as_tensor(ts.positions[views])
    rest = torch.as_tensor(ts.rest[views])
    return standard_body_features(P, rest, ENCODER_FPS), torch.as_tensor(ts.identity[views])


def sample_views(ts: TrainingSet, identities: np.ndarray, per_identity: int, rng: np.random.Generator) -> np.ndarray:
    """``per_identity`` distinct views (fewer if an identity has fewer) of each identity, concatenated."""
    out = []
    for i in identities:
        views = np.flatnonzero(ts.identity == i)
        out.append(rng.choice(views, size=min(per_identity, views.size), replace=False))
    return np.concatenate(out)


def _identities_in(ts: TrainingSet, split: str) -> np.ndarray:
    return np.unique(ts.identity[ts.views(split)])


def validation_loss(model: SemanticEncoderNet, ts: TrainingSet, views: np.ndarray, config: TrainConfig) -> float:
    """The contrastive loss of ``views`` in one batch, without gradients."""
    model.eval()
    with torch.no_grad():
        f, y = batch_tensors(ts, views)
        loss = float(supervised_contrastive_loss(model(f), y, config.temperature, config.positives))
    model.train()
    return loss


def train_encoder(ts: TrainingSet, out: str | Path, encoder: EncoderConfig | None = None,
                  config: TrainConfig = TrainConfig(), resume: bool = True, progress: bool = True) -> dict:
    """Train, keep a checkpoint in ``out``; returns ``{"history", "initial_val_loss", "best"}``.

    ``history`` has one entry per epoch: ``epoch``, ``train_loss`` (mean over its batches), ``val_loss``,
    ``lr``, ``seconds``. ``best`` is the kept checkpoint's ``epoch`` and ``val_loss``: the lowest
    validation loss, or with ``config.keep == "last"`` the last epoch (written after every epoch).
    """
    encoder = encoder or EncoderConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    train_ids = _identities_in(ts, "train")
    val_ids = _identities_in(ts, "val")
    if train_ids.size < 2 or val_ids.size < 1:
        raise ValueError(f"need at least 2 training and 1 validation identities, got {train_ids.size} and {val_ids.size}")
    val_views = sample_views(ts, val_ids, config.views_per_identity, np.random.default_rng(config.seed + 1))
    model = SemanticEncoderNet(encoder)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    per_epoch = int(np.ceil(train_ids.size / config.identities_per_batch))
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=config.epochs * per_epoch, eta_min=config.lr_min)
    state = {"epoch": 0, "history": [], "best_val": float("inf"), "best_epoch": -1,
             "initial_val_loss": validation_loss(model, ts, val_views, config)}
    resume_path = out / "resume.pt"
    meta = {"inputs": ENCODER_INPUTS,
            "training": {"train": asdict(config), "manifest_hash": ts.manifest_hash, "views": int(ts.positions.shape[0]),
                         "identities": {s: int(_identities_in(ts, s).size) for s in ("train", "val", "test")},
                         "window_frames": int(ts.positions.shape[1])}}
    if resume and resume_path.is_file():
        saved = torch.load(resume_path, weights_only=False)
        if saved["encoder"] == encoder.to_dict() and saved["progress"].get("meta") == meta:
            model.load_state_dict(saved["model"])
            optimiser.load_state_dict(saved["optimiser"])
            scheduler.load_state_dict(saved["scheduler"])
            state = saved["progress"]
            log.info("resuming at epoch %d", state["epoch"])
        else:
            log.warning("%s is from another configuration or training set: starting afresh", resume_path)
    state["meta"] = meta
    model.train()
    bar = tqdm(total=config.epochs, initial=state["epoch"], desc="encoder", unit="epoch", disable=not progress)
    while state["epoch"] < config.epochs:
        t0 = time.perf_counter()
        rng = np.random.default_rng(config.seed + 1000 + state["epoch"])
        order = rng.permutation(train_ids)
        losses = []
        for b in range(per_epoch):
            ids = order[b * config.identities_per_batch:(b + 1) * config.identities_per_batch]
            if ids.size < 2:  # a lone identity has no negatives
                ids = np.concatenate([ids, rng.choice(np.setdiff1d(train_ids, ids), 1)])
            views = sample_views(ts, ids, config.views_per_identity, rng)
            f, y = batch_tensors(ts, views)
            if config.hard_negatives:
                P, R = hard_negatives(ts, views, config.hard_negatives, rng)
                f = torch.cat([f, standard_body_features(torch.as_tensor(P), torch.as_tensor(R), ENCODER_FPS)])
                y = torch.cat([y, -1 - torch.arange(len(P), dtype=y.dtype)])  # a label of their own each
            loss = supervised_contrastive_loss(model(f), y, config.temperature, config.positives)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            scheduler.step()
            losses.append(loss.item())
        val = validation_loss(model, ts, val_views, config)
        state["epoch"] += 1
        entry = {"epoch": state["epoch"], "train_loss": float(np.mean(losses)), "val_loss": val,
                 "lr": scheduler.get_last_lr()[0], "seconds": time.perf_counter() - t0}
        state["history"].append(entry)
        if val < state["best_val"] or config.keep == "last":  # "best" is the kept checkpoint's
            state["best_val"], state["best_epoch"] = val, state["epoch"]
            save_encoder(out / "encoder", model, {**meta, "best": {"epoch": state["epoch"], "val_loss": val}})
        save_resume_state(resume_path, state_for_resume(model, optimiser, scheduler, state))
        bar.set_postfix(train=f"{entry['train_loss']:.3f}", val=f"{val:.3f}")
        bar.update()
    bar.close()
    return {"history": state["history"], "initial_val_loss": state["initial_val_loss"],
            "best": {"epoch": state["best_epoch"], "val_loss": state["best_val"]}}
