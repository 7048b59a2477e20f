"""The refinement field ``v(m, k, c)``: a spatio-temporal graph transformer over the 22 body joints.

Tokens (B, T, 22, 14) of ``inputs.step_tokens`` are grouped into patches of ``patch_frames`` frames;
each block is the encoder's (``learned.encoder.GraphTemporalBlock``: spatial attention over the joints
with a learned bias per skeleton hop distance, temporal attention over the patches of each joint, an
MLP). The condition enters every token: the target's per-joint condition (B, 22, 7), the source
embedding (B, D) and the step index (an embedding of ``min(k, steps - 1)``: a solve of more steps than
the field was trained on reuses the last trained index). A linear head turns each patch token back into
its frames: one raw 4-vector per frame and joint, (B, T, 22, 4). ``head = "smooth"`` (the default): one
4-vector per patch, interpolated between the patch centres over the frames (cubic convolution: continuous
in value and velocity), so the output has no jumps at patch borders (a jump is an acceleration that
E_curv charges for, and the directions the field imitates are time-smoothed); ``"frames"``:
``patch_frames`` independent 4-vectors per patch. ``provider.field_directions`` puts the output in each
rotation's tangent space and zeroes what the solver may not edit.

Configurations: ``SMALL`` (shipped, sized for a CPU) and ``REPORT`` (the report's 6 blocks x 320, 4
heads, MLP 768).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from learned.encoder import GraphTemporalBlock, hop_distances, patch_tokens
from learned.features import BODY_PARENTS
from learned.field.inputs import CONDITION_FEATURES, TOKEN_FEATURES


@dataclass(frozen=True)
class FieldConfig:
    """Architecture of the field."""

    blocks: int = 3
    hidden: int = 64
    heads: int = 4
    mlp: int = 128
    patch_frames: int = 8
    max_hops: int = 8
    steps: int = 4  # S, the trained step indices
    embed_dim: int = 128  # the source embedding's size (the encoder's)
    canonical: bool = True  # its tokens' motion features are turned to the first frame's heading (``inputs``)
    head: str = "smooth"  # "smooth": one output per patch, interpolated over its frames; "frames": one per frame

    def to_dict(self) -> dict:
        return asdict(self)


HEADS = ("smooth", "frames")
SMALL = FieldConfig()  # sized for training on 2 CPU cores within the hour (see the README's figures)
REPORT = FieldConfig(blocks=6, hidden=320, heads=4, mlp=768, patch_frames=4)
CONFIGS = {"small": SMALL, "report": REPORT}


class RefinementField(nn.Module):
    """``forward(tokens (B, T, 22, 14), condition (B, 22, 7), embedding (B, D), step (B,) int) -> (B, T, 22, 4)``."""

    def __init__(self, cfg: FieldConfig = SMALL):
        super().__init__()
        self.cfg = cfg
        H, J, P = cfg.hidden, len(BODY_PARENTS), cfg.patch_frames
        self.inp = nn.Linear(TOKEN_FEATURES * P, H)
        self.cond = nn.Sequential(nn.Linear(CONDITION_FEATURES, H), nn.GELU(), nn.Linear(H, H))
        self.source = nn.Linear(cfg.embed_dim, H)
        self.step = nn.Embedding(cfg.steps, H)
        self.joint = nn.Parameter(torch.randn(J, H) * 0.02)
        hops = np.minimum(hop_distances(BODY_PARENTS), cfg.max_hops)
        self.register_buffer("hops", torch.as_tensor(hops), persistent=False)
        self.hop_bias = nn.Embedding(cfg.max_hops + 1, cfg.heads)
        nn.init.zeros_(self.hop_bias.weight)
        self.blocks = nn.ModuleList(GraphTemporalBlock(cfg) for _ in range(cfg.blocks))
        self.norm = nn.LayerNorm(H)
        if cfg.head not in HEADS:
            raise ValueError(f"unknown field head {cfg.head!r}; known: {', '.join(HEADS)}")
        self.head = nn.Linear(H, 4 * (P if cfg.head == "frames" else 1))

    def _time_positions(self, patches: int, dtype: torch.dtype) -> torch.Tensor:
        """Sinusoidal positions (patches, H) of the patch index."""
        H = self.cfg.hidden
        t = torch.arange(patches, dtype=dtype) + 0.5
        freq = torch.exp(torch.arange(0, H, 2, dtype=dtype) * (-math.log(1000.0) / H))
        ang = t[:, None] * freq[None]
        return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)

    def forward(self, tokens: torch.Tensor, condition: torch.Tensor, embedding: torch.Tensor,
                step: torch.Tensor) -> torch.Tensor:
        B, T, J, _ = tokens.shape
        P = self.cfg.patch_frames
        x = patch_tokens(tokens, P)
        N = x.shape[1]
        step = torch.clamp(step, max=self.cfg.steps - 1)
        glob = self.source(embedding) + self.step(step)  # (B, H)
        x = (self.inp(x) + self.cond(condition)[:, None] + glob[:, None, None] + self.joint
             + self._time_positions(N, x.dtype)[None, :, None])
        bias = self.hop_bias(self.hops).permute(2, 0, 1).to(x.dtype)
        for block in self.blocks:
            x = block(x, bias)
        out = self.head(self.norm(x))
        if self.cfg.head == "frames":
            return out.reshape(B, N, J, P, 4).permute(0, 1, 3, 2, 4).reshape(B, N * P, J, 4)[:, :T]
        # (B, N, J, 4) at the patch centres -> (B, N * P, J, 4), cubic convolution between them (continuous
        # velocity, so no acceleration spikes at the centres either)
        per_patch = out.permute(0, 2, 3, 1).reshape(B * J * 4, 1, 1, N)
        frames = torch.nn.functional.interpolate(per_patch, size=(1, N * P), mode="bicubic", align_corners=False)
        return frames.reshape(B, J, 4, N * P).permute(0, 3, 1, 2)[:, :T]
