"""The runtime comparison's scaling runs: batch throughput and cost against clip length (``compare_runtime``).

**Batch throughput** (``--batch-sizes 1,8,64``): as many clips as the largest batch size, each
``--batch-frames`` frames at 60 fps, taken in turn from the pairs' IK retargetings (consecutive windows,
each with its source frames). ``direct``: every clip refined by ``refine_direct`` one after another (it
does not batch; its E_pen worker on, as in the rest of the comparison); ``learned`` at batch size B: the
clips in groups of B through ``refine_learned_batch`` (one forward of the field per step for the whole
group, then each clip's line search). Clips per second, and the mean final energy over the clips.
``--batch-processes N`` (N > 1) adds both methods with the clips dealt into N processes, one thread each
(``throughput_processes``): for a set of clips that is the fastest direct reference (measured in the README's
learned-field section), and the learned rows are compared with it too.

**Cost against clip length** (``--lengths 60,240,960,3840``): the pair whose IK retargeting at 60 fps is
longest, its first N frames (the clip repeated where it is shorter, the repeat noted), direct and learned
at K = 4: solve seconds and seconds per 120 frames.

**Cost against vertex count** (``--vertex-levels 0,1,2``): the first pair's first ``--batch-frames`` frames
at 60 fps on its target with the mesh subdivided 0, 1, 2... times (``subdivided``: each level about 4x the
vertices, the same surface and skinning), direct and learned at K = 4: the first run's seconds (direct's
builds the E_pen term and its worker for that mesh, which learned's then reuses) and the second run's (the
solve; a learned run computes the field's shape descriptor in both). The target's vertex count is also in
every row of the main comparison.

Builds (Functions, E_pen terms, the field) are made by an untimed run first. JSON lines, then a table.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from refm_opt.io.loaders import load_clip
from refm_opt.pipeline import RetargetOptions, retarget
from refm_opt.refine_direct import refine_direct
from refm_opt.skeleton import Character, Motion
from refm_opt.skinning import dense_weight_rows

from evaluation.tables import markdown_table
from evaluation.throughput_processes import refine_clips, split_row, throughput_options

SCALING_FPS = 60.0


def _retargeted(pairs: list) -> list:
    """(pair, IK motion) of each (clip path, target) at ``SCALING_FPS``."""
    out = []
    for clip_path, target in pairs:
        base = retarget(load_clip(clip_path), target, RetargetOptions(init="ik", fps=SCALING_FPS))
        out.append((base.pair, base.motion))
    return out


def clip_piece(pair, motion: Motion, a: int, b: int) -> tuple:
    """(pair, motion) of frames ``a:b``: the pair's source motion cut to the same frames."""
    return replace(pair, source=replace(pair.source, motion=pair.source.motion.frames(a, b))), motion.frames(a, b)


def batch_clips(retargeted: list, frames: int, count: int) -> list:
    """``count`` clips of ``frames`` frames, windows of each retargeting taken in turn (fewer if they run out)."""
    pieces = [[clip_piece(p, m, a, a + frames) for a in range(0, m.num_frames - frames + 1, frames)]
              for p, m in retargeted]
    out = []
    while len(out) < count and any(pieces):
        for queue in pieces:
            if queue and len(out) < count:
                out.append(queue.pop(0))
    return out


def _final_energy(report: dict) -> float:
    return float(report["energy"]["history"][-1])


def throughput_rows(clips: list, sizes: list[int], field_path, steps: int = 4, processes: int = 1) -> list[dict]:
    """Clips per second and mean final energy of direct (one by one) and learned at each batch size, in this
    process; with ``processes`` > 1 also of both (learned at the largest size) in that many processes."""
    options = throughput_options(steps)
    builds = list({c[0].target.path: c for c in clips}.values())  # one clip per target
    for method in ("direct", "learned"):
        refine_clips(method, builds, 1, field_path, options)  # builds, untimed
    rows = []
    for method, size in [("direct", 1)] + [("learned", size) for size in sizes]:
        t0 = time.perf_counter()
        reports = refine_clips(method, clips, size, field_path, options)
        seconds = time.perf_counter() - t0
        rows.append({"throughput": method, "batch": size, "processes": 1, "clips": len(clips), "seconds": seconds,
                     "clips_per_s": len(clips) / seconds, "energy": float(np.mean([_final_energy(r) for r in reports]))})
    if processes > 1:
        rows += [split_row(method, clips, max(sizes), field_path, processes, steps) for method in ("direct", "learned")]
    return rows


def _repeated(pair, motion: Motion, frames: int) -> tuple:
    """(pair, motion) of the first ``frames`` frames, the clip (and its source) repeated where it is shorter."""
    reps = -(-frames // motion.num_frames)

    def tile(m: Motion) -> Motion:
        root = np.concatenate([m.root_translation] * reps)[:frames]
        joints = None if m.joint_translations is None else np.concatenate([m.joint_translations] * reps)[:frames]
        return Motion(np.concatenate([m.rotations] * reps)[:frames], root, m.fps, joints)

    return replace(pair, source=replace(pair.source, motion=tile(pair.source.motion))), tile(motion)


def _refined(method: str, pair, motion: Motion, options, field_path) -> dict:
    """The report of one clip's ``direct`` or ``learned`` refinement (``options``: ``throughput_options``)."""
    if method == "direct":
        return refine_direct(pair, motion, options.config.refine)[1]
    from learned.field.refine import refine_learned

    return refine_learned(pair, motion, options, field_path)[1]


def length_rows(retargeted: list, lengths: list[int], field_path, steps: int = 4) -> list[dict]:
    """Solve seconds of direct and learned on the longest retargeting's first N frames, for each N."""
    pair, motion = max(retargeted, key=lambda pm: pm[1].num_frames)
    options = throughput_options(steps)
    rows = []
    for n in lengths:
        p, m = _repeated(pair, motion, n)
        for method in ("direct", "learned"):
            if n == lengths[0]:
                _refined(method, p, m, options, field_path)  # builds, untimed
            t0 = time.perf_counter()
            _refined(method, p, m, options, field_path)
            seconds = time.perf_counter() - t0
            rows.append({"length": method, "frames": n, "repeated": n > motion.num_frames, "seconds": seconds,
                         "s_per_120_frames": seconds * 120 / n})
    return rows


def subdivided(character: Character, times: int) -> Character:
    """``character`` with its mesh subdivided ``times`` times (each triangle into four, by edge midpoints): the
    same surface, each new vertex skinned by the mean of its edge's two vertices' weights, kept to the
    original's influences per vertex (the largest, renormalised)."""
    import trimesh

    vertices, faces = character.vertices, character.faces
    K = character.skin_joints.shape[1]
    dense = dense_weight_rows(character, np.arange(len(vertices)))  # (V, J)
    for _ in range(times):
        vertices, faces, attributes = trimesh.remesh.subdivide(vertices, faces, vertex_attributes={"w": dense})
        dense = attributes["w"]
    joints = np.argsort(-dense, axis=1)[:, :K]
    weights = np.take_along_axis(dense, joints, axis=1)
    return replace(character, vertices=vertices, faces=faces, skin_joints=joints,
                   skin_weights=weights / weights.sum(axis=1, keepdims=True))


def vertex_rows(retargeted: list, levels: list[int], frames: int, field_path, steps: int = 4) -> list[dict]:
    """First-run and solve seconds of direct and learned on the first pair's first ``frames`` frames, its target
    subdivided as many times as each of ``levels`` says (module notes)."""
    pair, motion = clip_piece(*retargeted[0], 0, frames)
    options = throughput_options(steps)
    rows = []
    for level in levels:
        character = subdivided(pair.target.character, level)
        p = replace(pair, target=replace(pair.target, character=character))
        for method in ("direct", "learned"):
            seconds = []
            for _ in range(2):  # direct's first run builds the E_pen term and its worker for this mesh
                t0 = time.perf_counter()
                report = _refined(method, p, motion, options, field_path)
                seconds.append(time.perf_counter() - t0)
            rows.append({"vertex_run": method, "subdivisions": level, "vertices": len(character.vertices),
                         "first_s": seconds[0], "solve_s": seconds[1], "energy": _final_energy(report)})
    return rows


def run_scaling(pairs: list, args) -> None:
    """The scaling runs ``args`` asks for (``--batch-sizes``, ``--lengths``, ``--vertex-levels``), printed (module
    notes)."""
    field = None if args.field is None else Path(args.field)
    retargeted = _retargeted(pairs)
    if args.batch_sizes:
        sizes = [int(b) for b in args.batch_sizes.split(",")]
        rows = throughput_rows(batch_clips(retargeted, args.batch_frames, max(sizes)), sizes, field,
                               processes=args.batch_processes)
        for row in rows:
            print(json.dumps(row), flush=True)
        print(markdown_table(rows, ("throughput", "batch", "processes", "clips", "seconds", "clips_per_s", "energy")))
    if args.lengths:
        rows = length_rows(retargeted, [int(n) for n in args.lengths.split(",")], field)
        for row in rows:
            print(json.dumps(row), flush=True)
        print(markdown_table(rows, ("length", "frames", "repeated", "seconds", "s_per_120_frames")))
    if args.vertex_levels:
        rows = vertex_rows(retargeted, [int(n) for n in args.vertex_levels.split(",")], args.batch_frames, field)
        for row in rows:
            print(json.dumps(row), flush=True)
        print(markdown_table(rows, ("vertex_run", "subdivisions", "vertices", "first_s", "solve_s", "energy")))
