"""The frozen encoder applied to clips: window embeddings, Sem_sim, and the CasADi E_sem embedding.

A clip of any length and frame rate is resampled (linearly) to 60 fps and
tiled into the encoder's windows (``window_frames``, the last one ending at
the clip's end; a shorter clip is one shorter window). Its embedding is the
(W, D) stack of window embeddings; Sem_sim of two clips with the same frames
is the mean over windows of their cosine similarity
(``evaluation.motion_metrics.semantic_similarity``), and
``E_sem = 1 - Sem_sim`` (``refm_opt.energy.functions``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.resample import resampled_length
from refm_opt.skeleton import Motion, Skeleton

from learned.checkpoint import load_encoder
from learned.shipped import shipped_encoder_path
from learned.encoder import SemanticEncoderNet
from learned.features import (
    ENCODER_FPS,
    body_positions,
    clip_windows,
    rest_body_positions,
    resample_frames,
    standard_body_features,
    torch_forward_positions,
    window_starts,
)


FUNCTIONS_KEPT = 16
EMBED_BATCH = 256  # windows the encoder sees at once when embedding a long clip (``SemanticModel.embed``)


class SemanticModel:
    """A frozen encoder with the window length it was trained on.

    Parameters
    ----------
    model : the encoder (eval mode).
    window_frames : window length at 60 fps.
    name : where it came from (for reports).
    """

    def __init__(self, model: SemanticEncoderNet, window_frames: int, name: str = "encoder"):
        self.model = model
        self.window_frames = int(window_frames)
        self.name = name
        self.embed_dim = model.cfg.embed_dim
        self._functions: dict = {}

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "SemanticModel":
        model, meta = load_encoder(path)
        name = f"{Path(path).with_suffix('').name} (training set {meta['training']['manifest_hash'][:12]})"
        return cls(model, meta["training"]["window_frames"], name)

    def num_windows(self, frames: int, fps: float) -> int:
        """How many windows a clip of ``frames`` at ``fps`` is tiled into."""
        return len(window_starts(resampled_length(frames, fps, ENCODER_FPS), self.window_frames))

    def embed_positions(self, positions: torch.Tensor, rest: torch.Tensor, fps: float,
                        batch: int | None = None) -> torch.Tensor:
        """Window embeddings (W, D) of body positions (T, 22, 3) with rest positions (22, 3); differentiable.

        ``batch``: when there are more windows, the encoder sees them ``batch`` at a time (bounded memory on
        long clips).
        """
        P = clip_windows(resample_frames(positions, fps), self.window_frames)
        features = standard_body_features(P, rest[None].expand(P.shape[0], -1, -1), ENCODER_FPS)
        if batch is None or P.shape[0] <= batch:
            return self.model(features)
        return torch.cat([self.model(features[a:a + batch]) for a in range(0, P.shape[0], batch)])

    def embed(self, skeleton: Skeleton, mapping: RigMapping, motion: Motion) -> np.ndarray:
        """Window embeddings (W, D), float64, of ``motion`` on its rig (unit rows)."""
        P = torch.as_tensor(body_positions(skeleton, mapping, motion), dtype=torch.float32)
        rest = torch.as_tensor(rest_body_positions(skeleton, mapping), dtype=torch.float32)
        with torch.no_grad():
            return self.embed_positions(P, rest, motion.fps, EMBED_BATCH).double().numpy()

    def embedding_function(self, skeleton: Skeleton, mapping: RigMapping, frames: int, fps: float):
        """CasADi Function ``(Q (4J, T), R (3, T)) -> emb (D, W)`` with a torch reverse derivative (cached)."""
        from learned.casadi_embedding import EmbeddingCallback

        key = (skeleton, frames, float(fps))
        if key not in self._functions:
            self._functions[key] = EmbeddingCallback(self, skeleton, mapping, frames, fps)
            while len(self._functions) > FUNCTIONS_KEPT:  # as many as the energy Functions cached
                self._functions.pop(next(iter(self._functions)))
        return self._functions[key]

    def embed_rotations(self, skeleton: Skeleton, joints: np.ndarray, rest: torch.Tensor, rotations: torch.Tensor,
                        root: torch.Tensor, fps: float) -> torch.Tensor:
        """Window embeddings (W, D) from local rotations (T, J, 4) and root (T, 3) by torch FK; differentiable."""
        return self.embed_positions(torch_forward_positions(skeleton, joints, rotations, root), rest, fps)


@lru_cache(maxsize=1)
def shipped_semantic_model() -> SemanticModel:
    """The encoder that ships with the package."""
    return SemanticModel.from_checkpoint(shipped_encoder_path())


