"""What a page plays: each group's source skeleton and results as embedded GLBs, with their hits and metrics.

A panel is a JSON-ready dict:

- ``label``, ``kind`` (``skeleton`` for the source, ``mesh`` for a result),
  ``fps``, ``frames``;
- ``glb``: the motion as a GLB file, base64. A result's GLB is written anew
  by ``refm_opt.io.gltf_write`` from the character and motion as read, so
  its one mesh primitive has the character's vertex order, which the hit
  indices use; the source's holds the skeleton (a skin without a mesh);
- a measured result also has ``hits``: ``all`` (the standard Pen metric's
  penetrating query vertices: their nearest body vertex faces them) and
  ``strict`` (those strict Pen counts), each base64 little-endian int32
  arrays ``offsets`` (T + 1,) and ``vertices``, frame t's hits being
  ``vertices[offsets[t]:offsets[t + 1]]``; ``pen_limb`` and
  ``pen_strict`` per frame (fractions), and ``metrics`` (limb Pen, strict
  Pen, Pen, the rest floors, Curv, Sem_sim, foot skate; ``None`` where a
  metric needs a source with the result's frames and there is none).

Metrics are measured here, on the motion as the file holds it, not copied
from the report: the page shows what the file does.
"""

from __future__ import annotations

import base64
import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np

from refm_opt.errors import InputError
from refm_opt.io.gltf_write import glb_bytes
from refm_opt.io.loaders import LoadedClip, LoadedTarget, load_clip, load_target
from refm_opt.joints_by_name import motion_for_skeleton
from refm_opt.mapping.rig_mapping import map_rig
from refm_opt.resample import resample
from refm_opt.skeleton import Motion

from evaluation.view.results import ResultFile, ResultGroup

SHOWN_METRICS = ("pen_limb", "pen_strict", "pen", "rest_pen_limb", "rest_pen_strict", "curv", "sem_sim", "foot_skate")


def b64(data: bytes) -> str:
    """Base64 text of ``data``."""
    return base64.b64encode(data).decode("ascii")


def source_panel(clip: LoadedClip, label: str) -> dict:
    """The source clip's skeleton panel."""
    return {"label": label, "kind": "skeleton", "fps": float(clip.motion.fps), "frames": clip.motion.num_frames,
            "glb": b64(glb_bytes(clip.skeleton, None, clip.motion))}


def load_result(result: ResultFile) -> tuple[LoadedTarget, Motion]:
    """The character and the motion on its skeleton of a result file.

    Raises
    ------
    InputError when the character has no skinned mesh or the motion does not fit its skeleton.
    """
    character_file = result.target or result.path
    target = load_target(character_file)
    if target.character is None:
        raise InputError("holds no skinned character to show the result on (give --target)", character_file)
    clip = load_clip(result.path)
    return target, motion_for_skeleton(clip.motion, clip.skeleton, target.skeleton, str(result.path))


def source_on_frames(clip: LoadedClip | None, motion: Motion) -> LoadedClip | None:
    """The source with ``motion``'s frames (resampled to its rate when that makes them match), or None."""
    if clip is None:
        return None
    source = clip.motion
    if source.num_frames != motion.num_frames and abs(source.fps - motion.fps) > 1e-6:
        source = resample(source, motion.fps)
    if source.num_frames != motion.num_frames:
        return None
    return LoadedClip(clip.path, clip.skeleton, source)


def hit_lists(penetrating: np.ndarray) -> dict:
    """Per-frame penetrating vertices (T, V) bool as base64 int32 ``offsets`` (T + 1,) and ``vertices``."""
    frames, vertices = np.nonzero(penetrating)
    offsets = np.concatenate([[0], np.cumsum(np.bincount(frames, minlength=penetrating.shape[0]))])
    return {"offsets": b64(offsets.astype("<i4").tobytes()), "vertices": b64(vertices.astype("<i4").tobytes())}


class PanelBuilder:
    """Builds the panels of groups; loads each source once and builds each target's metric evaluator once."""

    def __init__(self):
        self._evaluators: dict[bytes, object] = {}
        self._sources: dict[Path, LoadedClip] = {}

    def source(self, path: Path) -> LoadedClip:
        """The source clip at ``path`` (read once)."""
        if path not in self._sources:
            self._sources[path] = load_clip(path)
        return self._sources[path]

    def evaluator(self, path: Path, target: LoadedTarget):
        """The ``MotionEvaluator`` of the character read from ``path``; results holding the same character
        (a batch's outputs on one target: same rest skeleton, mesh and skin) share one."""
        from evaluation.metrics import MotionEvaluator

        c = target.character
        digest = hashlib.sha1()
        for array in (c.skeleton.offsets, c.skeleton.rest_rotations, c.vertices, c.faces, c.skin_joints, c.skin_weights):
            digest.update(np.ascontiguousarray(array).tobytes())
        key = digest.digest() + "\0".join(c.skeleton.names).encode()
        if key not in self._evaluators:
            self._evaluators[key] = MotionEvaluator(c, map_rig(target.skeleton, None, path))
        return self._evaluators[key]

    def group_panels(self, group: ResultGroup, labels: list[str] | None = None, source_label: str | None = None,
                     measure: bool = True) -> list[dict]:
        """The source panel (when the group has a source) and one panel per result, labelled ``labels``
        (default: the results' labels) and ``source_label`` (default: ``source: <file name>``)."""
        source = None if group.source is None else self.source(group.source)
        panels = [] if source is None else [source_panel(source, source_label or f"source: {group.source.name}")]
        for k, result in enumerate(group.results):
            panels.append(self.result_panel(result, result.label if labels is None else labels[k], source, measure))
        return panels

    def result_panel(self, result: ResultFile, label: str, source: LoadedClip | None, measure: bool = True) -> dict:
        """A result's mesh panel; ``measure`` adds the hits and metrics (the study shows neither)."""
        target, motion = load_result(result)
        # The mesh is named "character" (a read character is named after its file, e.g. a study's method).
        character = replace(target.character, name="character")
        panel = {"label": label, "kind": "mesh", "fps": float(motion.fps), "frames": motion.num_frames,
                 "glb": b64(glb_bytes(target.skeleton, character, motion))}
        if not measure:
            return panel
        evaluator = self.evaluator(result.target or result.path, target)
        pen = evaluator.pen.evaluate(motion, keep_flags=True)
        matched = source_on_frames(source, motion)
        triplet = None if matched is None else (
            matched.skeleton, map_rig(matched.skeleton, None, matched.path), matched.motion)
        metrics = {**pen.as_dict(), **evaluator.evaluate(motion, triplet, mesh=False)}
        panel.update(hits={"all": hit_lists(pen.penetrating), "strict": hit_lists(pen.penetrating_strict)},
                     pen_limb=[round(float(x), 6) for x in pen.per_frame_limb],
                     pen_strict=[round(float(x), 6) for x in pen.per_frame_strict],
                     metrics={k: metrics.get(k) for k in SHOWN_METRICS})
        if matched is None:
            panel["note"] = ("no source with this result's frames: Sem_sim and foot skate not measured"
                             if source is not None else "no source given: Sem_sim and foot skate not measured")
        return panel
