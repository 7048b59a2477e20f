"""Held-out statistics of an encoder (the report's appendix table).

Over the embeddings ``z`` (N, D, unit rows) of a split's views:

- ``positive_cos``: mean cosine of pairs with the same identity (motion)
  on *different* characters;
- ``negative_cos``: mean cosine of pairs with different identities, also
  split into ``negative_cos_same_character`` and ``..._other_character``;
- ``intra_distance`` / ``inter_distance``: mean Euclidean distance of
  same-identity pairs (any characters) / different-identity pairs;
- ``separation_ratio``: ``1 - intra_distance / inter_distance`` (1: every
  class a point, 0: classes no tighter than the whole set).
"""

from __future__ import annotations

import numpy as np
import torch

from learned.encoder import SemanticEncoderNet
from learned.train_encoder import batch_tensors
from learned.training_set import TrainingSet


def embed_views(model: SemanticEncoderNet, ts: TrainingSet, views: np.ndarray, batch: int = 256) -> np.ndarray:
    """Embeddings (n, D) of training-set views, without gradients."""
    model.eval()
    out = []
    with torch.no_grad():
        for a in range(0, views.size, batch):
            f, c, _ = batch_tensors(ts, views[a:a + batch])
            out.append(model(f, c).double().numpy())
    return np.concatenate(out) if out else np.zeros((0, model.cfg.embed_dim))


def embedding_statistics(z: np.ndarray, identity: np.ndarray, character: np.ndarray) -> dict:
    """The module's statistics of embeddings ``z`` (N, D) with labels ``identity`` (N,) and ``character`` (N,)."""
    cos = z @ z.T
    dist = np.sqrt(np.maximum(2.0 - 2.0 * cos, 0.0))
    upper = np.triu(np.ones(cos.shape, bool), k=1)
    same_id = (identity[:, None] == identity[None, :]) & upper
    same_char = character[:, None] == character[None, :]
    neg = (identity[:, None] != identity[None, :]) & upper

    def mean(values: np.ndarray) -> float | None:
        return float(values.mean()) if values.size else None

    intra, inter = mean(dist[same_id]), mean(dist[neg])
    return {
        "views": int(z.shape[0]),
        "identities": int(np.unique(identity).size),
        "positive_cos": mean(cos[same_id & ~same_char]),
        "negative_cos": mean(cos[neg]),
        "negative_cos_same_character": mean(cos[neg & same_char]),
        "negative_cos_other_character": mean(cos[neg & ~same_char]),
        "intra_distance": intra,
        "inter_distance": inter,
        "separation_ratio": None if intra is None or not inter else 1.0 - intra / inter,
    }


def heldout_statistics(model: SemanticEncoderNet, ts: TrainingSet, split: str = "test") -> dict:
    """``embedding_statistics`` of every view of ``split``."""
    views = ts.views(split)
    return embedding_statistics(embed_views(model, ts, views), ts.identity[views], ts.character[views])


def statistics_table(stats: dict) -> str:
    """Markdown table of ``embedding_statistics``."""
    lines = ["| statistic | value |", "|---|---:|"]
    for key, value in stats.items():
        lines.append(f"| {key} | {'' if value is None else (f'{value:.4f}' if isinstance(value, float) else value)} |")
    return "\n".join(lines)
