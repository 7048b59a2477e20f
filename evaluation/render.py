"""Pictures: chosen frames of motions on the target mesh with penetrating vertices in red, and Pen over time.

Software rendering with matplotlib (no GPU, no display): triangles painted
back to front, shaded by their normal, faces touching a penetrating vertex
drawn red. Usage::

    python -m evaluation.render SOURCE --target CHARACTER -o frames.png [--plot pen.png]
        [--frames 0,30,60,90] [--methods copy] [--clip-frames A:B]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from evaluation.penetration import PenetrationMetric, PenResult  # noqa: E402
from refm_opt.kinematics import motion_world  # noqa: E402
from refm_opt.skeleton import Character, Motion  # noqa: E402
from refm_opt.skinning import skin_vertices  # noqa: E402
from evaluation.script import run_script

SKIN = np.array([0.86, 0.70, 0.58])
HIT = np.array([0.85, 0.08, 0.08])


def draw_mesh(ax, vertices: np.ndarray, faces: np.ndarray, highlight: np.ndarray | None = None) -> None:
    """Front view (x right, y up, looking along -z) of a mesh (V, 3) with (V,) bool vertices highlighted."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    colour = shade[:, None] * SKIN
    if highlight is not None:
        hit = highlight[faces].any(axis=1)
        colour[hit] = shade[hit, None] * 0.4 + 0.6 * HIT
    order = np.argsort(tri[:, :, 2].mean(axis=1))  # far (small z) first
    ax.add_collection(PolyCollection(tri[order][:, :, :2], facecolors=colour[order], edgecolors="none"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.axis("off")


def render_frames(
    character: Character, motions: dict[str, Motion], frames: list[int], metric: PenetrationMetric,
    path: str | Path, title: str = "",
) -> dict[str, PenResult]:
    """A grid (methods x frames) of posed meshes with penetrations in red; returns each method's Pen."""
    results = {}
    fig, axes = plt.subplots(len(motions), len(frames), figsize=(2.4 * len(frames), 4.2 * len(motions)),
                             squeeze=False)
    for row, (name, motion) in enumerate(motions.items()):
        pos, rot = motion_world(character.skeleton, motion)
        frames_here = [f for f in frames if f < motion.num_frames]
        result = metric.evaluate_world(pos[frames_here], rot[frames_here], keep_flags=True)
        results[name] = metric.evaluate_world(pos, rot)
        verts = skin_vertices(character, pos[frames_here], rot[frames_here])
        for col, f in enumerate(frames_here):
            ax = axes[row, col]
            draw_mesh(ax, verts[col], character.faces, result.penetrating[col])
            ax.set_title(f"{name}  frame {f}\nlimb Pen {result.per_frame_limb[col]:.3f}  "
                         f"strict {result.per_frame_strict[col]:.3f}  Pen {result.per_frame[col]:.3f}", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return results


def plot_pen_over_time(results: dict[str, PenResult], fps: float, path: str | Path, title: str = "") -> None:
    """Limb Pen, strict Pen and Pen per frame for each method, with the rest-pose floors as dotted lines."""
    fig, axes = plt.subplots(1, 3, figsize=(16, 3.6), sharex=True)
    for name, r in results.items():
        t = np.arange(r.per_frame.size) / fps
        line, = axes[0].plot(t, r.per_frame_limb, label=f"{name} (mean {r.pen_limb:.4f})")
        axes[1].plot(t, r.per_frame_strict, color=line.get_color(), label=f"{name} (mean {r.pen_strict:.4f})")
        axes[2].plot(t, r.per_frame, color=line.get_color(), label=f"{name} (mean {r.pen:.3f})")
    any_r = next(iter(results.values()))
    for ax, floor, what in ((axes[0], any_r.rest_pen_limb, "limb Pen"), (axes[1], any_r.rest_pen_strict, "Pen strict"),
                            (axes[2], any_r.rest_pen, "Pen")):
        ax.axhline(floor, color="grey", linestyle=":", label=f"rest-pose floor {floor:.3f}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(what)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    from refm_opt.io.loaders import load_clip, load_target
    from refm_opt.pipeline import RetargetOptions, retarget

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source")
    ap.add_argument("--target", required=True)
    ap.add_argument("-o", "--output", required=True, help="PNG of the frames")
    ap.add_argument("--plot", help="PNG of Pen over time")
    ap.add_argument("--frames", default="0,30,60,90")
    ap.add_argument("--methods", default="copy", help="comma-separated init[+refine] names")
    ap.add_argument("--clip-frames", help="source frames A:B")
    args = ap.parse_args(argv)
    clip, target = load_clip(args.source), load_target(args.target)
    motions, pair = {}, None
    for method in args.methods.split(","):
        init, _, refine = method.partition("+")
        result = retarget(clip, target, RetargetOptions(init=init, refine=refine or "none", frames=args.clip_frames))
        motions[method], pair = result.motion, result.pair
    metric = PenetrationMetric(target.character, pair.target.mapping)
    title = f"{Path(args.source).name} on {Path(args.target).name}"
    results = render_frames(target.character, motions, [int(f) for f in args.frames.split(",")], metric,
                            args.output, title)
    if args.plot:
        plot_pen_over_time(results, clip.motion.fps, args.plot, title)
    for name, r in results.items():
        print(json.dumps({"method": name, **r.as_dict()}))
    print(f"wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))


if __name__ == "__main__":
    run_script(main)
