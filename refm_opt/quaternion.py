"""Unit-quaternion algebra on NumPy arrays.

Glossary
--------
q : (..., 4) float
    Unit quaternion in **w, x, y, z** order (scalar first). ``q`` and ``-q``
    are the same rotation.
R : (..., 3, 3) float
    Rotation matrix acting on column vectors, ``v' = R @ v``.
rotvec : (..., 3) float
    Axis times angle, radians.
euler : (..., 3) float
    Angles in radians for an intrinsic axis sequence such as ``"ZYX"``,
    meaning ``R = Rz(a0) @ Ry(a1) @ Rx(a2)``: the convention of BVH channel
    lists. Degrees appear only in file readers and writers.

All functions broadcast over any number of leading dimensions. Conversions to
other libraries' x, y, z, w order happen only in the ``*_xyzw`` adapters.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from refm_opt.chunks import frame_chunks

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of the given leading ``shape``; returns ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Scale ``q`` (..., 4) to unit norm; zero quaternions become identity.

    Rows are first divided by their largest component, so finite inputs near the float range (1e308) do not
    overflow the norm.
    """
    q = np.asarray(q, dtype=float)
    big = np.abs(q).max(axis=-1, keepdims=True)
    if np.any(big > 1e150):
        q = q / np.where(big > 1e150, big, 1.0)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = q / np.maximum(n, eps)
    bad = n[..., 0] < eps
    if np.any(bad):
        out[bad] = identity()
    return out


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of (..., 4) quaternions (``b`` applied first)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate of (..., 4) quaternions; the inverse for unit quaternions."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def inverse(q: np.ndarray) -> np.ndarray:
    """Inverse of (..., 4) quaternions of any non-zero norm."""
    q = np.asarray(q, dtype=float)
    return conjugate(q) / np.sum(q * q, axis=-1, keepdims=True)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) vectors (broadcast); ``np.cross`` without its per-call axis handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) to rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        (
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4), ``w >= 0``.

    Matrices that are not exactly orthonormal are projected onto the nearest
    rotation first (Shepperd's method on the largest diagonal term).
    """
    R = np.asarray(R, dtype=float)
    lead = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack((tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]), axis=-1)
    pick = np.argmax(cand, axis=-1)
    q = np.empty((m.shape[0], 4))
    # Case w largest.
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    q0 = np.stack(
        (0.25 * s, (m[:, 2, 1] - m[:, 1, 2]) / s, (m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 1, 0] - m[:, 0, 1]) / s), -1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 1e-300)) * 2.0
    q1 = np.stack(
        ((m[:, 2, 1] - m[:, 1, 2]) / s, 0.25 * s, (m[:, 0, 1] + m[:, 1, 0]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s), -1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1e-300)) * 2.0
    q2 = np.stack(
        ((m[:, 0, 2] - m[:, 2, 0]) / s, (m[:, 0, 1] + m[:, 1, 0]) / s, 0.25 * s, (m[:, 1, 2] + m[:, 2, 1]) / s), -1
    )
    s = np.sqrt(np.maximum(1.0 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1], 1e-300)) * 2.0
    q3 = np.stack(
        ((m[:, 1, 0] - m[:, 0, 1]) / s, (m[:, 0, 2] + m[:, 2, 0]) / s, (m[:, 1, 2] + m[:, 2, 1]) / s, 0.25 * s), -1
    )
    for k, qk in enumerate((q0, q1, q2, q3)):
        sel = pick == k
        q[sel] = qk[sel]
    q = normalize(q)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(lead + (4,))


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) from unit ``axis`` (..., 3) and ``angle`` (...) in radians."""
    axis = np.asarray(axis, dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis), axis=-1)


def from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), radians, to unit quaternions (..., 4)."""
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1)
    half = 0.5 * angle
    # sin(half)/angle with its Taylor series near zero for finite results.
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate((np.cos(half)[..., None], scale[..., None] * rotvec), axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) to rotation vectors (..., 3), angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    small = s < 1e-8
    scale = np.where(small, 2.0 + angle**2 / 12.0, angle / np.where(small, 1.0, s))
    return scale[..., None] * q[..., 1:]


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle (...) in radians, in [0, pi], of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (...) in radians of the relative rotation between ``a`` and ``b`` (..., 4)."""
    return angle(multiply(conjugate(a), b))


def between_vectors(u: np.ndarray, v: np.ndarray, fallback_axis: np.ndarray | None = None) -> np.ndarray:
    """Shortest-arc rotation (..., 4) taking direction ``u`` to direction ``v`` (..., 3).

    For (almost) opposite vectors the arc is ambiguous: the half turn is taken
    about ``fallback_axis`` (..., 3) projected orthogonal to ``u`` (default: the
    axis of ``u`` with the smallest component).
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    u, v = np.broadcast_arrays(u / np.linalg.norm(u, axis=-1, keepdims=True), v / np.linalg.norm(v, axis=-1, keepdims=True))
    w = 1.0 + np.sum(u * v, axis=-1, keepdims=True)
    q = np.concatenate((w, np.cross(u, v)), axis=-1)
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        uo = u[opposite]
        if fallback_axis is None:
            basis = np.eye(3)[np.argmin(np.abs(uo), axis=-1)]
        else:
            basis = np.broadcast_to(np.asarray(fallback_axis, dtype=float), u.shape)[opposite]
        axis = basis - np.sum(basis * uo, axis=-1, keepdims=True) * uo
        degenerate = np.linalg.norm(axis, axis=-1) < 1e-9
        if np.any(degenerate):
            other = np.eye(3)[np.argmin(np.abs(uo[degenerate]), axis=-1)]
            axis[degenerate] = np.cross(uo[degenerate], other)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        q[opposite] = np.concatenate((np.zeros(axis.shape[:-1] + (1,)), axis), axis=-1)
    return normalize(q)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation from ``a`` to ``b`` (..., 4) at fraction ``t`` (...).

    Takes the short way (flips ``b`` where ``<a, b> < 0``); falls back to
    normalised linear interpolation for nearly equal inputs.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    t = np.asarray(t, dtype=float)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def sign_continuity(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so consecutive quaternions have ``<q[t], q[t-1]> >= 0``.

    Works through the frames by chunks (``refm_opt.chunks``): one copy of ``q`` and small temporaries.
    """
    q = np.moveaxis(np.array(q, dtype=float), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q, 0, axis)
    previous = q[0].copy()  # the last frame before the chunk, as given (signs compare given quaternions)
    running = np.ones(q.shape[1:-1])  # product of the flips so far
    for a, b in frame_chunks(q.shape[0] - 1):
        part = q[a + 1:b + 1]
        dots = np.empty(part.shape[:-1])
        dots[0] = np.sum(part[0] * previous, axis=-1)
        dots[1:] = np.sum(part[1:] * part[:-1], axis=-1)
        previous = part[-1].copy()
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0) * running
        running = flips[-1]
        part *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def tangent_project(g: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Project vectors ``g`` (..., 4) onto the tangent space of the unit sphere at ``q``: ``g - <g,q> q``."""
    g = np.asarray(g, dtype=float)
    q = np.asarray(q, dtype=float)
    return g - np.sum(g * q, axis=-1, keepdims=True) * q


def yaw_quaternion(angle_rad: np.ndarray) -> np.ndarray:
    """Rotations (..., 4) about the +Y (up) axis by ``angle_rad`` (...)."""
    a = 0.5 * np.asarray(angle_rad, dtype=float)
    z = np.zeros_like(a)
    return np.stack((np.cos(a), z, np.sin(a), z), axis=-1)


def to_xyzw(q: np.ndarray) -> np.ndarray:
    """Adapter: w, x, y, z (..., 4) to x, y, z, w (glTF, SciPy)."""
    return np.asarray(q, dtype=float)[..., [1, 2, 3, 0]]


def from_xyzw(q: np.ndarray) -> np.ndarray:
    """Adapter: x, y, z, w (..., 4) to w, x, y, z."""
    return np.asarray(q, dtype=float)[..., [3, 0, 1, 2]]


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in EULER_ORDERS:
        raise ValueError(f"Euler order {order!r} is not one of {EULER_ORDERS}")
    return order


def from_euler(euler: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (..., 3), radians, to quaternions (..., 4).

    ``order`` is one of the six Tait-Bryan sequences, e.g. ``"ZYX"`` for
    ``R = Rz(euler[..., 0]) @ Ry(euler[..., 1]) @ Rx(euler[..., 2])``.
    """
    order = _check_order(order)
    euler = np.asarray(euler, dtype=float)
    q = None
    for k, axis in enumerate(order):
        half = 0.5 * euler[..., k]
        qk = np.zeros(euler.shape[:-1] + (4,))
        qk[..., 0] = np.cos(half)
        qk[..., 1 + "XYZ".index(axis)] = np.sin(half)
        q = qk if q is None else multiply(q, qk)
    return q


def to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Quaternions (..., 4) to intrinsic Euler angles (..., 3), radians, in ``order``.

    The middle angle lies in [-pi/2, pi/2]; at gimbal lock the last angle is 0.
    """
    order = _check_order(order)
    q = np.asarray(q, dtype=float)
    lead = q.shape[:-1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock notice
        e = Rotation.from_quat(to_xyzw(q.reshape(-1, 4))).as_euler(order)
    return e.reshape(lead + (3,))


def unwrap_euler(euler: np.ndarray, axis: int = 0) -> np.ndarray:
    """Make Euler angle tracks (T, ..., 3), radians, continuous over ``axis`` by 2*pi shifts.

    Shifts by whole turns leave every rotation unchanged; curve editors then
    show no 360 degree jumps.
    """
    return np.unwrap(np.asarray(euler, dtype=float), axis=axis)
