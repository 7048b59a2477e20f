"""The data model: ``Skeleton``, ``Motion`` and ``Character`` (frozen, array-holding).

Conventions: quaternions (..., 4) w, x, y, z; positions in metres, Y up;
``J`` joints with ``parents[0] == -1`` and parents before children; ``T``
frames; ``V`` vertices; ``K`` skin influences per vertex.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.chunks import frame_chunks
from refm_opt.errors import InputError
from refm_opt.kinematic_chain import chain_forward

MAX_FPS = 1000.0  # frames per second; above this a frame rate is taken for a malformed value

def _unit_rows(q: np.ndarray) -> np.ndarray:
    """``q`` (T, J, 4) with rows renormalised only where they are not unit already (keeps bits intact).

    Raises InputError at the first frame holding a zero quaternion. By chunks of frames (``refm_opt.chunks``):
    no (T, J, 4) temporary; ``q`` itself is copied only if a row changes.
    """
    out = q
    for a, b in frame_chunks(q.shape[0]):
        part = q[a:b]
        norm2 = np.sum(part * part, axis=-1)
        if np.any(norm2 < 1e-12):
            t = a + int(np.argmax(np.any(norm2 < 1e-12, axis=-1)))
            raise InputError("zero quaternion in rotations", where=f"frame {t}")
        off = np.abs(norm2 - 1.0) > 1e-12
        if off.any():
            if out is q:
                out = q.copy()
            out[a:b] = np.where(off[..., None], quat.normalize(part), part)
    return out


def _first_non_finite(arr: np.ndarray) -> int | None:
    """The first frame of ``arr`` (T, ...) holding a NaN or inf, or None (by chunks of frames)."""
    for a, b in frame_chunks(arr.shape[0]):
        bad = ~np.isfinite(arr[a:b].reshape(b - a, -1)).all(axis=-1)
        if bad.any():
            return a + int(np.argmax(bad))
    return None


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy with its rest (bind) pose.

    Attributes
    ----------
    names : tuple of str, length J
        Unique joint names as in the source file.
    parents : (J,) int
        Parent index per joint; ``-1`` for the root (joint 0 only).
    offsets : (J, 3) float, metres
        Rest translation of each joint in its parent's frame (world for the root).
    rest_rotations : (J, 4) float
        Rest (bind) local rotation of each joint, w, x, y, z.
    is_end : (J,) bool
        Joints that carry no animation channel (BVH End Sites, glTF leaf tips).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray
    is_end: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        J = len(names)
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=float)
        rest = np.asarray(self.rest_rotations, dtype=float)
        is_end = np.zeros(J, bool) if self.is_end is None else np.asarray(self.is_end, dtype=bool).reshape(-1)
        if J == 0:
            raise InputError("skeleton has no joints")
        if parents.shape != (J,) or offsets.shape != (J, 3) or rest.shape != (J, 4) or is_end.shape != (J,):
            raise InputError(
                f"skeleton arrays disagree: {J} names, parents {parents.shape}, offsets {offsets.shape}, "
                f"rest_rotations {rest.shape}, is_end {is_end.shape}; expected (J,), (J, 3), (J, 4), (J,)"
            )
        seen: dict[str, int] = {}
        for j, n in enumerate(names):
            if n in seen:
                raise InputError(f"joint name {n!r} is used twice (joints {seen[n]} and {j})", where=f"joint {n!r}")
            seen[n] = j
        if parents[0] != -1:
            raise InputError(f"the first joint {names[0]!r} must be the root (parent -1), got {parents[0]}")
        for j in range(1, J):
            if not 0 <= parents[j] < j:
                raise InputError(
                    f"joint {names[j]!r} has parent index {parents[j]}: parents must come before children "
                    "(a cycle or a second root?)",
                    where=f"joint {names[j]!r}",
                )
        for arr, what in ((offsets, "offset"), (rest, "rest rotation")):
            bad = ~np.isfinite(arr).all(axis=-1)
            if bad.any():
                j = int(np.argmax(bad))
                raise InputError(f"{what} of joint {names[j]!r} is not finite: {arr[j].tolist()}", where=f"joint {names[j]!r}")
        norms = np.linalg.norm(rest, axis=-1)
        if np.any(norms < 1e-6):
            j = int(np.argmax(norms < 1e-6))
            raise InputError(f"rest rotation of joint {names[j]!r} is a zero quaternion", where=f"joint {names[j]!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _frozen(parents))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "rest_rotations", _frozen(_unit_rows(rest)))
        object.__setattr__(self, "is_end", _frozen(is_end))

    @property
    def num_joints(self) -> int:
        """Number of joints J."""
        return len(self.names)

    @cached_property
    def index(self) -> dict[str, int]:
        """Joint name -> index."""
        return {n: j for j, n in enumerate(self.names)}

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Child indices of every joint."""
        kids: list[list[int]] = [[] for _ in self.names]
        for j in range(1, self.num_joints):
            kids[int(self.parents[j])].append(j)
        return tuple(tuple(k) for k in kids)

    @cached_property
    def rest_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Rest-pose world positions (J, 3) and world rotations (J, 4)."""
        pos, rot = chain_forward(self.parents, self.offsets, self.rest_rotations[None], self.offsets[:1])
        return _frozen(pos[0]), _frozen(rot[0])

    def with_names(self, names: tuple[str, ...]) -> "Skeleton":
        """A copy with other joint names."""
        return Skeleton(tuple(names), self.parents, self.offsets, self.rest_rotations, self.is_end)

    def scaled(self, factor: float) -> "Skeleton":
        """A copy with every offset multiplied by ``factor`` (unit change)."""
        return Skeleton(self.names, self.parents, self.offsets * factor, self.rest_rotations, self.is_end)


def check_fps(fps: float, path: str | None = None, where: str | None = None) -> float:
    """``fps`` as a float if it is a finite rate in (0, ``MAX_FPS``]; else ``InputError`` naming ``path`` and ``where``."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"frame rate must be a number, got {fps!r}", path, where) from None
    if not (np.isfinite(value) and 0 < value <= MAX_FPS):
        raise InputError(f"frame rate must be in (0, {MAX_FPS:g}] frames per second, got {fps!r}", path, where)
    return value


@dataclass(frozen=True, eq=False)
class Motion:
    """Skeletal animation: local rotations and root translation per frame.

    Attributes
    ----------
    rotations : (T, J, 4) float
        Local joint rotations, w, x, y, z (absolute, not relative to rest).
    root_translation : (T, 3) float, metres
        Local translation of joint 0 (its world position).
    fps : float
        Frames per second.
    joint_translations : (T, J, 3) float or None, metres
        Animated local translations of all joints where the file animates
        them (None: every non-root joint sits at its rest offset).
    """

    rotations: np.ndarray
    root_translation: np.ndarray
    fps: float
    joint_translations: np.ndarray | None = None

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotations, dtype=float)
        tr = np.asarray(self.root_translation, dtype=float)
        if rot.ndim != 3 or rot.shape[-1] != 4:
            raise InputError(f"rotations must be (T, J, 4), got {rot.shape}")
        T = rot.shape[0]
        if T == 0:
            raise InputError("the clip has no frames (empty clip)")
        if tr.shape != (T, 3):
            raise InputError(f"root_translation must be ({T}, 3), got {tr.shape}")
        check_fps(self.fps)
        for arr, what in ((rot, "rotation"), (tr, "root translation")):
            bad = _first_non_finite(arr)
            if bad is not None:
                raise InputError(f"{what} is not finite (NaN or inf)", where=f"frame {bad}")
        rot = _unit_rows(rot)
        jt = self.joint_translations
        if jt is not None:
            jt = np.asarray(jt, dtype=float)
            if jt.shape != (T, rot.shape[1], 3):
                raise InputError(f"joint_translations must be ({T}, {rot.shape[1]}, 3), got {jt.shape}")
            bad = _first_non_finite(jt)
            if bad is not None:
                raise InputError("joint translation is not finite (NaN or inf)", where=f"frame {bad}")
            jt = _frozen(jt)
        object.__setattr__(self, "rotations", _frozen(rot))
        object.__setattr__(self, "root_translation", _frozen(tr))
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "joint_translations", jt)

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return self.rotations.shape[0]

    @property
    def num_joints(self) -> int:
        """Number of joints J."""
        return self.rotations.shape[1]

    def check_skeleton(self, skeleton: Skeleton, path: str | None = None) -> None:
        """Raise ``InputError`` unless this motion has one track per joint of ``skeleton``."""
        if self.num_joints != skeleton.num_joints:
            raise InputError(
                f"motion has {self.num_joints} joints but the skeleton has {skeleton.num_joints} (mismatched skeleton)",
                path,
            )

    def frames(self, start: int, stop: int) -> "Motion":
        """Frames ``start:stop`` (Python slice semantics, negative allowed)."""
        sl = slice(start, stop)
        jt = None if self.joint_translations is None else self.joint_translations[sl]
        return Motion(self.rotations[sl], self.root_translation[sl], self.fps, jt)

    def scaled(self, factor: float) -> "Motion":
        """Translations multiplied by ``factor`` (unit change)."""
        jt = None if self.joint_translations is None else self.joint_translations * factor
        return Motion(self.rotations, self.root_translation * factor, self.fps, jt)


@dataclass(frozen=True, eq=False)
class Character:
    """A skinned character in its rest (bind) pose.

    Attributes
    ----------
    name : str
    skeleton : Skeleton
    vertices : (V, 3) float, metres
        Rest mesh, in the pose given by ``skeleton.rest_world``.
    faces : (F, 3) int
        Triangles.
    skin_joints : (V, K) int
        Influencing joint per vertex and slot.
    skin_weights : (V, K) float
        Weights, each row sums to 1.
    """

    name: str
    skeleton: Skeleton
    vertices: np.ndarray
    faces: np.ndarray
    skin_joints: np.ndarray
    skin_weights: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        f = np.asarray(self.faces, dtype=np.int64)
        sj = np.asarray(self.skin_joints, dtype=np.int64)
        sw = np.asarray(self.skin_weights, dtype=float)
        V = v.shape[0] if v.ndim == 2 else -1
        if v.ndim != 2 or v.shape[1] != 3 or V == 0:
            raise InputError(f"character {self.name!r}: vertices must be (V, 3) with V > 0, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"character {self.name!r}: faces must be (F, 3), got {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= V):
            raise InputError(f"character {self.name!r}: face index out of range 0..{V - 1}")
        if sj.shape != sw.shape or sj.ndim != 2 or sj.shape[0] != V:
            raise InputError(f"character {self.name!r}: skin arrays must be (V, K) with V={V}, got {sj.shape} and {sw.shape}")
        if not np.isfinite(v).all():
            raise InputError(f"character {self.name!r}: vertex {int(np.argmax(~np.isfinite(v).all(1)))} is not finite")
        J = self.skeleton.num_joints
        if sj.size and (sj.min() < 0 or sj.max() >= J):
            raise InputError(f"character {self.name!r}: skin joint index out of range 0..{J - 1}")
        sums = sw.sum(axis=1)
        if np.any(~np.isfinite(sw)) or np.any(sw < -1e-6) or np.any(np.abs(sums - 1.0) > 1e-3):
            bad = int(np.argmax(~np.isfinite(sums) | (np.abs(sums - 1.0) > 1e-3) | np.any(sw < -1e-6, axis=1)))
            raise InputError(f"character {self.name!r}: skin weights of vertex {bad} do not sum to 1: {sw[bad].tolist()}")
        object.__setattr__(self, "vertices", _frozen(v))
        object.__setattr__(self, "faces", _frozen(f))
        object.__setattr__(self, "skin_joints", _frozen(sj))
        object.__setattr__(self, "skin_weights", _frozen(sw))

    @property
    def num_vertices(self) -> int:
        """Number of vertices V."""
        return self.vertices.shape[0]

    @property
    def height(self) -> float:
        """Height (m) of the rest mesh: its extent along +Y (what E_pen and Pen divide depths by)."""
        return float(np.ptp(self.vertices[:, 1]))
