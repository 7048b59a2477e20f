"""Time resampling and cropping of motions."""

from __future__ import annotations

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.chunks import frame_chunks
from refm_opt.skeleton import Motion


def resampled_length(num_frames: int, fps: float, new_fps: float) -> int:
    """Frames of a ``num_frames`` clip at ``fps`` resampled to ``new_fps`` over the same duration."""
    return int(np.floor((num_frames - 1) * new_fps / fps + 1e-6)) + 1


def _neighbours(T: int, fps: float, new_fps: float, n: int,
                start: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source frame pairs (n,), (n,) and blend factors (n,) for frames ``start..start+n-1`` at ``new_fps``
    (clamped at the end)."""
    src_t = np.arange(start, start + n) * fps / new_fps
    k = np.clip(np.floor(src_t).astype(np.int64), 0, max(T - 2, 0))
    u = np.clip(src_t - k, 0.0, 1.0) if T > 1 else np.zeros(n)
    return k, np.minimum(k + 1, T - 1), u


def slerp_frames(rotations: np.ndarray, fps: float, new_fps: float, num_frames: int, start: int = 0) -> np.ndarray:
    """Rotations (T, J, 4) at ``fps`` slerped to frames ``start..start+num_frames-1`` at ``new_fps``
    (num_frames, J, 4), by chunks of frames (bounded temporaries on long clips, ``refm_opt.chunks``)."""
    k, k1, u = _neighbours(rotations.shape[0], fps, new_fps, num_frames, start)
    out = np.empty((num_frames,) + rotations.shape[1:])
    for a, b in frame_chunks(num_frames):
        out[a:b] = quat.slerp(rotations[k[a:b]], rotations[k1[a:b]],
                              np.broadcast_to(u[a:b, None], (b - a, rotations.shape[1])))
    return out


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` sampled at ``fps`` over the same duration (slerp for rotations, linear for translations).

    Returns ``resampled_length(T, motion.fps, fps)`` frames; the same motion when ``fps`` equals its rate.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if abs(fps - motion.fps) < 1e-9:
        return motion
    return resample_window(motion, fps, 0, None)


def resample_window(motion: Motion, fps: float, start: int, stop: int | None) -> Motion:
    """Frames ``start:stop`` of ``resample(motion, fps)`` without resampling the rest (a window of a long clip)."""
    if abs(fps - motion.fps) < 1e-9:
        return motion.frames(start, stop)
    n = resampled_length(motion.num_frames, motion.fps, fps)
    start, stop, _ = slice(start, stop).indices(n)
    k, k1, u = _neighbours(motion.num_frames, motion.fps, fps, stop - start, start)
    rot = slerp_frames(motion.rotations, motion.fps, fps, stop - start, start)
    lerp = lambda x: x[k] + u.reshape((-1,) + (1,) * (x.ndim - 1)) * (x[k1] - x[k])  # noqa: E731
    jt = None if motion.joint_translations is None else lerp(motion.joint_translations)
    return Motion(rot, lerp(motion.root_translation), fps, jt)


def parse_frame_range(text: str, num_frames: int) -> tuple[int, int]:
    """``"A:B"`` (Python slice bounds, either side optional) -> (start, stop) clipped to the clip.

    Raises ``ValueError`` for malformed text or an empty range.
    """
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"frame range must look like A:B, got {text!r}")
    try:
        a = int(parts[0]) if parts[0].strip() else 0
        b = int(parts[1]) if parts[1].strip() else num_frames
    except ValueError:
        raise ValueError(f"frame range must hold integers, got {text!r}") from None
    start, stop, _ = slice(a, b).indices(num_frames)
    if stop <= start:
        raise ValueError(f"frame range {text!r} selects no frame of a {num_frames}-frame clip")
    return start, stop
