"""All metrics of a motion on a target character, as one JSON-ready dict.

Keys: ``pen_limb``, ``pen_strict`` (the headline Pen figures), ``pen``, and
``rest_pen_limb``, ``rest_pen_strict``, ``rest_pen`` (the character's
rest-pose floor), ``curv`` (m/s^2), ``mse`` (height-normalised, ``None``
without ground truth), ``sem_sim`` (``None`` without an encoder),
``foot_skate`` (m/s during the source's contacts, ``None`` without a
source), ``foot_skate_weighted`` (m/s), ``floor_pen`` (m), ``frames``.
"""

from __future__ import annotations

import time

from refm_opt.mapping.rig_mapping import RigMapping, map_rig
from refm_opt.plugins import SemanticModel
from refm_opt.skeleton import Character, Motion, Skeleton

from evaluation.motion_metrics import (
    curvature,
    floor_penetration,
    foot_skating,
    foot_skating_weighted,
    position_error,
    semantic_similarity,
)
from evaluation.penetration import PenetrationMetric


def default_encoder() -> SemanticModel | None:
    """The installed semantic encoder (``refm.plugins``), or None."""
    from refm_opt.plugins import registry

    factory = registry().semantic_model
    return factory() if factory is not None else None


class MotionEvaluator:
    """Metrics of motions on one character (the penetration set-up is built once).

    Parameters
    ----------
    character : the skinned target.
    mapping : its canonical mapping (default: ``map_rig``).
    encoder : semantic encoder for Sem_sim; ``"default"``: the installed one (``default_encoder``), None: off.
    """

    def __init__(self, character: Character, mapping: RigMapping | None = None,
                 encoder: SemanticModel | None | str = "default"):
        self.character = character
        self.mapping = mapping or map_rig(character.skeleton)
        self.encoder = default_encoder() if encoder == "default" else encoder
        self.pen = PenetrationMetric(character, self.mapping)
        self.floor = float(character.vertices[:, 1].min())
        self.pen_seconds = 0.0  # time spent in the Pen metric so far (s), for reports and benchmarks

    def evaluate(
        self,
        motion: Motion,
        source: tuple[Skeleton, RigMapping, Motion] | None = None,
        ground_truth: tuple[Skeleton, RigMapping, Motion] | None = None,
        mesh: bool = True,
    ) -> dict:
        """The metric dict of ``motion`` (on the character's skeleton); ``mesh=False`` leaves out the Pen
        family and the floor penetration (the metrics that skin the mesh)."""
        sk = self.character.skeleton
        t0 = time.perf_counter()
        pen = self.pen.evaluate(motion) if mesh else None
        self.pen_seconds += time.perf_counter() - t0
        out = pen.as_dict() if mesh else {}
        out["curv"] = curvature(sk, self.mapping, motion)
        out["mse"] = None if ground_truth is None else position_error(sk, self.mapping, motion, *ground_truth)
        out["sem_sim"] = semantic_similarity(self.encoder, source, (sk, self.mapping, motion))
        out["foot_skate"] = foot_skating(sk, self.mapping, motion, source)
        out["foot_skate_weighted"] = foot_skating_weighted(sk, self.mapping, motion, self.floor)
        out["floor_pen"] = floor_penetration(pen.lowest, self.floor) if mesh else None
        out["frames"] = motion.num_frames
        return out
