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

``motion_checks`` asks whether an encoder is lenient. Against the source
view of each identity (the clip's window on its own CMU skeleton) it gives
the mean Sem_sim (cosine) of the right motion on other bodies (``copy``,
``ik``) and of wrong ones made from the copy (``learned.wrong_motions``:
``mirrored``, ``frozen_arm`` for the right arm, ``shifted`` by 0.5 s) and
``other_clip`` (the copy of an identity from another clip).
``retrieval_top1`` is the share of copy views whose nearest source view
(cosine, over every identity of the split) is their own.
"""

from __future__ import annotations

import numpy as np
import torch

from learned.encoder import SemanticEncoderNet
from learned.features import ENCODER_FPS, standard_body_features
from learned.training_set import TrainingSet
from learned.wrong_motions import frozen_arm, mirrored, shifted


def embed_views(model: SemanticEncoderNet, ts: TrainingSet, views: np.ndarray, batch: int = 256) -> np.ndarray:
    """Embeddings (n, D) of training-set views, without gradients."""
    return embed_positions(model, ts.positions[views], ts.rest[views], batch)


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


def embed_positions(model: SemanticEncoderNet, P: np.ndarray, rest: np.ndarray, batch: int = 256) -> np.ndarray:
    """Embeddings (n, D) of body-position windows (n, T, 22, 3) with their rests (n, 22, 3), without gradients."""
    model.eval()
    out = []
    with torch.no_grad():
        for a in range(0, len(P), batch):
            f = standard_body_features(torch.as_tensor(P[a:a + batch]), torch.as_tensor(rest[a:a + batch]), ENCODER_FPS)
            out.append(model(f).double().numpy())
    return np.concatenate(out) if out else np.zeros((0, model.cfg.embed_dim))


def motion_checks(model: SemanticEncoderNet, ts: TrainingSet, split: str = "test", seed: int = 0) -> dict:
    """Sem_sim of right and wrong motions against the source views, and cross-body retrieval (module notes)."""
    views = ts.views(split)
    source_init = ts.inits.index("source")
    src = views[ts.init[views] == source_init]
    source_of = {int(ts.identity[v]): int(v) for v in src}
    z_src = embed_positions(model, ts.positions[src], ts.rest[src])
    row_of = {int(ts.identity[v]): k for k, v in enumerate(src)}
    key = {i: ts.identities[i].rsplit("#", 1) for i in source_of}
    rng = np.random.default_rng(seed)
    out: dict = {"identities": len(source_of)}
    for init in ("copy", "ik"):
        if init not in ts.inits:
            continue
        tv = views[ts.init[views] == ts.inits.index(init)]
        if tv.size == 0:
            continue
        rows = np.array([row_of[int(ts.identity[v])] for v in tv])
        z = embed_positions(model, ts.positions[tv], ts.rest[tv])
        out[init] = float(np.mean(np.sum(z * z_src[rows], axis=1)))
        if init != "copy":
            continue
        out["retrieval_top1"] = float(np.mean(np.argmax(z @ z_src.T, axis=1) == rows))
        out["mirrored"] = float(np.mean(np.sum(embed_positions(model, mirrored(ts.positions[tv]), mirrored(ts.rest[tv]))
                                                * z_src[rows], axis=1)))
        frozen = np.stack([frozen_arm(ts.positions[v]) for v in tv])
        out["frozen_arm"] = float(np.mean(np.sum(embed_positions(model, frozen, ts.rest[tv]) * z_src[rows], axis=1)))
        moved = [(shifted(ts, int(v)), v, r) for v, r in zip(tv, rows)]
        moved = [(P, v, r) for P, v, r in moved if P is not None]
        if moved:
            P, vs, rs = (np.stack(a) for a in zip(*moved))
            out["shifted"] = float(np.mean(np.sum(embed_positions(model, P, ts.rest[vs]) * z_src[rs], axis=1)))
        clips = np.array([key[int(ts.identity[v])][0] for v in tv])
        other = np.array([rng.choice(np.flatnonzero(clips != c)) if np.any(clips != c) else -1 for c in clips])
        if np.all(other >= 0):
            out["other_clip"] = float(np.mean(np.sum(z[other] * z_src[rows], axis=1)))
    return out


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
