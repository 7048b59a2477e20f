"""The field as the solver's direction provider: one forward pass per step, no energy gradient.

``FieldDirection`` is a ``refm_opt.solver.DirectionProvider`` with ``needs_gradient = False``, so the
solver's loop evaluates energy values only (the same step set, K, accept/reject and mask as the
direct refinement). ``field_directions`` maps the field's per-body-joint output onto the rig: each
body joint the rig has receives its 4-vector, put in the tangent space of the joint's current rotation
(``g - <g, q> q``); every other joint, and every joint the solver may not edit, gets zero.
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


class FieldDirection:
    """Direction provider of a trained field on one target (``descriptor``); see the module notes.

    ``forwards`` counts the field's forward passes.
    """

    needs_gradient = False

    def __init__(self, field: RefinementField, descriptor: TargetDescriptor):
        self.field = field.eval()
        self.descriptor = descriptor
        self.condition = descriptor.condition[None]
        self.forwards = 0

    def __call__(self, context: StepContext) -> np.ndarray:
        tokens = step_tokens(self.descriptor, context.skeleton, context.rotations, context.initial.rotations,
                             context.initial.root_translation, context.initial.fps, context.editable_mask)
        if context.source_embeddings is None:
            embedding = torch.zeros(1, self.field.cfg.embed_dim)
        else:
            embedding = torch.as_tensor(np.asarray(context.source_embeddings).mean(axis=1), dtype=torch.float32)[None]
        with torch.no_grad():
            raw = self.field(tokens[None], self.condition, embedding, torch.tensor([context.step]))[0]
        self.forwards += 1
        return field_directions(self.descriptor, raw.double().numpy(), context.rotations, context.editable_mask)
