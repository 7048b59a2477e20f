"""The semantic encoder: a graph transformer over the body joints with temporal attention.

Input: window features (B, T, 22, 9) on the standard body
(``learned.features.standard_body_features``, which no body's proportions
change, so the encoder reads no rest skeleton). Frames are grouped into patches of
``patch_frames`` (tokens (B, T/P, 22, C)); each block runs

- spatial attention over the 22 joints of a patch, with a learned bias per
  head and skeleton hop distance (the graph),
- temporal attention over the patches of each joint, with sinusoidal time
  positions in seconds,
- an MLP,

all pre-norm with residuals. Mean pooling over tokens, a two-layer head and
L2 normalisation give the ``embed_dim`` embedding. Windows of any length
work (the last patch is padded by repeating the last frame).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from learned.features import BODY_PARENTS, ENCODER_FPS, FEATURES


@dataclass(frozen=True)
class EncoderConfig:
    """Architecture (the report: 4 layers, hidden 128, 128-d output)."""

    layers: int = 4
    hidden: int = 128
    heads: int = 4
    mlp: int = 256
    embed_dim: int = 128
    patch_frames: int = 10
    max_hops: int = 8

    def to_dict(self) -> dict:
        return asdict(self)


def hop_distances(parents: tuple[int, ...]) -> np.ndarray:
    """Graph distance (J, J) between joints of a tree given by ``parents``."""
    J = len(parents)
    d = np.full((J, J), J, dtype=np.int64)
    np.fill_diagonal(d, 0)
    for j, p in enumerate(parents):
        if p >= 0:
            d[j, p] = d[p, j] = 1
    for k in range(J):  # Floyd-Warshall on a tiny graph
        d = np.minimum(d, d[:, k:k + 1] + d[k:k + 1, :])
    return d


class _Attention(nn.Module):
    def __init__(self, hidden: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.out = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
        N, L, C = x.shape
        q, k, v = self.qkv(x.contiguous()).reshape(N, L, 3, self.heads, C // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)  # (N, heads, L, C/heads)
        return self.out(y.transpose(1, 2).reshape(N, L, C))


def patch_tokens(frames: torch.Tensor, patch: int) -> torch.Tensor:
    """Frame tokens (B, T, J, F) as patch tokens (B, ceil(T / patch), J, patch * F); the last patch is padded
    by repeating the last frame."""
    B, T, J, Fd = frames.shape
    pad = (-T) % patch
    if pad:
        frames = torch.cat([frames, frames[:, -1:].expand(B, pad, J, Fd)], dim=1)
    N = frames.shape[1] // patch
    return frames.reshape(B, N, patch, J, Fd).permute(0, 1, 3, 2, 4).reshape(B, N, J, patch * Fd)


class GraphTemporalBlock(nn.Module):
    """Spatial attention over joints (with a graph bias), temporal attention over patches, an MLP; pre-norm
    residuals on tokens (B, P, J, hidden). ``cfg`` gives ``hidden``, ``heads`` and ``mlp``."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        H = cfg.hidden
        self.norm_s, self.norm_t, self.norm_m = nn.LayerNorm(H), nn.LayerNorm(H), nn.LayerNorm(H)
        self.spatial = _Attention(H, cfg.heads)
        self.temporal = _Attention(H, cfg.heads)
        self.mlp = nn.Sequential(nn.Linear(H, cfg.mlp), nn.GELU(), nn.Linear(cfg.mlp, H))

    def forward(self, x: torch.Tensor, graph_bias: torch.Tensor) -> torch.Tensor:
        B, P, J, C = x.shape
        s = self.spatial(self.norm_s(x).reshape(B * P, J, C), graph_bias)
        x = x + s.reshape(B, P, J, C)
        t = self.temporal(self.norm_t(x).transpose(1, 2).reshape(B * J, P, C))
        x = x + t.reshape(B, J, P, C).transpose(1, 2)
        return x + self.mlp(self.norm_m(x))


class SemanticEncoderNet(nn.Module):
    """``forward(features (B, T, 22, 9)) -> embeddings (B, embed_dim)``, unit norm."""

    def __init__(self, cfg: EncoderConfig = EncoderConfig()):
        super().__init__()
        self.cfg = cfg
        H, J = cfg.hidden, len(BODY_PARENTS)
        self.inp = nn.Linear(FEATURES * cfg.patch_frames, H)
        self.joint = nn.Parameter(torch.randn(J, H) * 0.02)
        hops = np.minimum(hop_distances(BODY_PARENTS), cfg.max_hops)
        self.register_buffer("hops", torch.as_tensor(hops), persistent=False)
        self.hop_bias = nn.Embedding(cfg.max_hops + 1, cfg.heads)
        nn.init.zeros_(self.hop_bias.weight)
        self.blocks = nn.ModuleList(GraphTemporalBlock(cfg) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(H)
        self.head = nn.Sequential(nn.Linear(H, H), nn.GELU(), nn.Linear(H, cfg.embed_dim))

    def _time_positions(self, P: int, dtype: torch.dtype) -> torch.Tensor:
        """Sinusoidal positions (P, H) of patch centres in seconds."""
        H = self.cfg.hidden
        t = (torch.arange(P, dtype=dtype) + 0.5) * self.cfg.patch_frames / ENCODER_FPS
        freq = torch.exp(torch.arange(0, H, 2, dtype=dtype) * (-math.log(100.0) / H)) * 2 * math.pi
        ang = t[:, None] * freq[None]
        return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        x = patch_tokens(features, self.cfg.patch_frames)
        P = x.shape[1]
        x = self.inp(x) + self.joint + self._time_positions(P, x.dtype)[None, :, None]
        bias = self.hop_bias(self.hops).permute(2, 0, 1).to(x.dtype)  # (heads, J, J)
        for block in self.blocks:
            x = block(x, bias)
        pooled = self.norm(x).mean(dim=(1, 2))
        return F.normalize(self.head(pooled), dim=-1)
