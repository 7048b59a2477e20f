"""The field as the solver's direction provider: one forward pass per step, no energy gradient.

``FieldDirection`` is a ``refm_opt.solver.DirectionProvider`` with ``needs_gradient = False``, so the
solver's loop evaluates energy values only (the same step set, K, accept/reject and mask as the
direct refinement). ``field_directions`` maps the field's per-body-joint output onto the rig: each
body joint the rig has receives its 4-vector, put in the tangent space of the joint's current rotation
(``g - <g, q> q``); every other joint, and every joint the solver may not edit, gets zero.
``batch_directions`` gives many clips' directions from one forward pass (the batched API).
"""

from __future__ import annotations

import numpy as np
import torch

from refm_opt.solver import StepContext

from learned.field.inputs import TargetDescriptor, step_tokens
from learned.field.model import RefinementField


def field_directions(descriptor: TargetDescriptor, raw: np.ndarray, rotations: np.ndarray,
                     editable: np.ndarray) -> np.ndarray:
    """Rig directions (T, J, 4) from the field's output (T, 22, 4) at rotations (T, J, 4) (module notes)."""
    out = np.zeros_like(rotations)
    keep = descriptor.direct & editable[descriptor.joints]
    out[:, descriptor.joints[keep]] = raw[:, keep]
    out -= np.sum(out * rotations, axis=-1, keepdims=True) * rotations
    return out


def _inputs(field: RefinementField, descriptor: TargetDescriptor, context: StepContext):
    """(tokens (T, 22, 14), condition (22, 7), embedding (D,)) of one step."""
    tokens = step_tokens(descriptor, context.skeleton, context.rotations, context.initial.rotations,
                         context.initial.root_translation, context.initial.fps, context.editable_mask,
                         field.cfg.canonical)
    if context.source_embeddings is None:
        embedding = torch.zeros(field.cfg.embed_dim)
    else:
        embedding = torch.as_tensor(np.asarray(context.source_embeddings).mean(axis=1), dtype=torch.float32)
    return tokens, descriptor.condition, embedding


def batch_directions(field: RefinementField, steps: list[tuple[TargetDescriptor, StepContext]]) -> list[np.ndarray]:
    """The directions (T_i, J_i, 4) of many clips' steps from one forward pass. Clips may differ in rig and
    length: shorter ones are padded with their last frame, which the temporal attention sees, so a padded
    clip's directions can differ slightly from its own forward's (batch clips of one length where it matters)."""
    inputs = [_inputs(field, d, c) for d, c in steps]
    T = max(t.shape[0] for t, _, _ in inputs)
    tokens = torch.stack([torch.cat([t, t[-1:].expand(T - t.shape[0], *t.shape[1:])]) for t, _, _ in inputs])
    with torch.no_grad():
        raw = field(tokens, torch.stack([c for _, c, _ in inputs]), torch.stack([e for _, _, e in inputs]),
                    torch.tensor([c.step for _, c in steps])).double().numpy()
    return [field_directions(d, raw[k, :c.rotations.shape[0]], c.rotations, c.editable_mask)
            for k, (d, c) in enumerate(steps)]


class FieldDirection:
    """Direction provider of a trained field on one target (``descriptor``); see the module notes.

    ``forwards`` counts the field's forward passes.
    """

    needs_gradient = False

    def __init__(self, field: RefinementField, descriptor: TargetDescriptor):
        self.field = field.eval()
        self.descriptor = descriptor
        self.forwards = 0

    def __call__(self, context: StepContext) -> np.ndarray:
        self.forwards += 1
        return batch_directions(self.field, [(self.descriptor, context)])[0]
