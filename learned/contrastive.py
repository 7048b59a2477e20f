"""The report's supervised contrastive loss.

For anchor ``i`` with positives ``P(i)`` (same label, ``i`` excluded) and
similarities ``s_ia = <z_i, z_a> / tau`` over the whole batch ``A``
(``i`` itself included, as the report keeps the self-similarity in the
denominator)::

    L_i = -log( (1/|P(i)|) sum_{p in P(i)} exp(s_ip) / sum_{a in A} exp(s_ia) )

The positives are averaged inside the log (``positives="inside"``, the
report's); ``positives="outside"`` averages their log-probabilities instead
(Khosla et al.'s L_out), ``L_i = -(1/|P(i)|) sum_p log(exp(s_ip) / sum_a
exp(s_ia))``, which keeps charging a positive that lags the others (the
packaged encoder's, at ``tau`` 0.05: ``train_encoder.TrainConfig``). ``L``
is the mean over anchors that have a positive; a batch without any raises
``ValueError``.
"""

from __future__ import annotations

import math

import torch


POSITIVES = ("inside", "outside")


def supervised_contrastive_loss(z: torch.Tensor, labels: torch.Tensor, temperature: float = 0.1,
                                positives: str = "inside") -> torch.Tensor:
    """Mean loss over anchors of L2-normalised embeddings ``z`` (N, D) with integer ``labels`` (N,)."""
    N = z.shape[0]
    sim = z @ z.T / temperature  # (N, N)
    eye = torch.eye(N, dtype=torch.bool, device=z.device)
    positive = (labels[:, None] == labels[None, :]) & ~eye
    counts = positive.sum(dim=1)
    has = counts > 0
    if not bool(has.any()):
        raise ValueError("supervised contrastive loss: no anchor in the batch has a positive")
    log_denominator = torch.logsumexp(sim, dim=1)
    if positives == "outside":
        loss = log_denominator - sim.masked_fill(~positive, 0.0).sum(dim=1) / counts.clamp(min=1).to(sim.dtype)
    elif positives == "inside":
        log_positive_sum = torch.logsumexp(sim.masked_fill(~positive, -math.inf), dim=1)
        loss = log_denominator - (log_positive_sum - torch.log(counts.clamp(min=1).to(sim.dtype)))
    else:
        raise ValueError(f"positives must be one of {POSITIVES}, got {positives!r}")
    return loss[has].mean()
