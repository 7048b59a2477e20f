"""Model checkpoints (the encoder, the refinement field): ``NAME.safetensors`` (weights) beside ``NAME.json`` (config and provenance).

The JSON holds the model's config under its key (``encoder``: the
``EncoderConfig`` fields, ``field``: the ``FieldConfig`` fields),
``training`` (what was trained on, including the training set's manifest
hash) and any figures the trainer adds.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_text

from learned.encoder import EncoderConfig, SemanticEncoderNet
from learned.features import ENCODER_INPUTS


def checkpoint_files(path: str | Path) -> tuple[Path, Path]:
    """(weights, JSON) files of a checkpoint path given with or without either suffix."""
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


def save_model(path: str | Path, model: torch.nn.Module, meta: dict, key: str) -> Path:
    """Write a model's weights and JSON (``meta`` plus its config under ``key``), each atomically; the weights path."""
    weights, info = checkpoint_files(path)
    weights.parent.mkdir(parents=True, exist_ok=True)
    tmp = weights.with_name(weights.name + ".tmp")
    save_file({k: v.detach().contiguous() for k, v in model.state_dict().items()}, str(tmp))
    os.replace(tmp, weights)
    atomic_write_text(info, json.dumps({**meta, key: model.cfg.to_dict()}, indent=2))
    return weights


def _read_meta(path: str | Path, key: str) -> dict:
    """A ``key`` checkpoint's JSON (a clear error naming the file when it is missing or not a JSON object)."""
    info = checkpoint_files(path)[1]
    if not info.is_file():
        raise InputError(f"{key} checkpoint file missing", info)
    try:
        meta = json.loads(info.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"bad {key} config: {exc}", info) from None
    if not isinstance(meta, dict):
        raise InputError(f"bad {key} config: not a JSON object", info)
    return meta


def load_model(path: str | Path, key: str, config_type, model_type) -> tuple[torch.nn.Module, dict]:
    """The frozen (eval mode, no grad) model and its JSON from ``path`` (with or without suffix): the config
    ``config_type(**json[key])`` and the weights of ``model_type(config)``."""
    weights, info = checkpoint_files(path)
    if not weights.is_file():
        raise InputError(f"{key} checkpoint file missing", weights)
    meta = _read_meta(path, key)
    try:
        cfg = config_type(**meta[key])
    except (KeyError, TypeError) as exc:
        raise InputError(f"bad {key} config: {exc}", info) from None
    model = model_type(cfg)
    try:
        model.load_state_dict(load_file(str(weights)))
    except (RuntimeError, OSError, ValueError) as exc:
        raise InputError(f"weights do not fit the config: {exc}", weights) from None
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model, meta


def save_encoder(path: str | Path, model: SemanticEncoderNet, meta: dict) -> Path:
    """Write the encoder's weights and JSON (each atomically); returns the weights path."""
    return save_model(path, model, meta, "encoder")


def load_encoder(path: str | Path) -> tuple[SemanticEncoderNet, dict]:
    """The frozen (eval mode, no grad) encoder and its JSON from ``path`` (with or without suffix).

    An encoder trained on other input features than ``ENCODER_INPUTS`` (one from before the standard
    body: no ``inputs`` entry) is refused: its embeddings would mean nothing here.
    """
    inputs = _read_meta(path, "encoder").get("inputs")
    if inputs != ENCODER_INPUTS:
        raise InputError(f"encoder reads inputs {inputs!r}, this code gives {ENCODER_INPUTS!r}: retrain it "
                         "(refm train-encoder)", checkpoint_files(path)[1])
    return load_model(path, "encoder", EncoderConfig, SemanticEncoderNet)


def install_checkpoint(source: str | Path, dest: str | Path) -> None:
    """Copy the checkpoint ``source`` (weights and JSON, path without suffix) over ``dest`` (the packaged one)."""
    for src, dst in zip(checkpoint_files(source), checkpoint_files(dest)):
        shutil.copyfile(src, dst)
    print(f"installed as {dest}")


def state_for_resume(model: SemanticEncoderNet, optimiser, scheduler, progress: dict) -> dict:
    """Everything needed to continue training (for ``torch.save``)."""
    return {"model": model.state_dict(), "optimiser": optimiser.state_dict(), "scheduler": scheduler.state_dict(),
            "progress": progress, "encoder": model.cfg.to_dict()}


def save_resume_state(path: Path, state: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
