"""Open source clips and target characters by file extension."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from refm_opt.errors import InputError, NoAnimationError, NoSkinnedMeshError
from refm_opt.io.bvh import read_bvh
from refm_opt.io.bvh_positions import PositionChoice
from refm_opt.io.fbx_read import read_fbx
from refm_opt.io.input_file import check_input_file
from refm_opt.io.gltf_read import read_gltf_character, read_gltf_motion, read_gltf_skeleton
from refm_opt.skeleton import Character, Motion, Skeleton
from refm_opt.units import unit_name

MOTION_SUFFIXES = (".bvh", ".glb", ".gltf", ".fbx")
TARGET_SUFFIXES = (".glb", ".gltf", ".fbx", ".bvh")


@dataclass(frozen=True)
class LoadedClip:
    """A clip as read: skeleton, motion, and the BVH channel layout, unit and position convention when it was a BVH."""

    path: Path
    skeleton: Skeleton
    motion: Motion
    bvh_channels: tuple[tuple[str, ...], ...] | None = None
    unit: str = "m"
    bvh_positions: PositionChoice | None = None


@dataclass(frozen=True)
class LoadedTarget:
    """A target: skeleton, the skinned character if the file has a mesh, and a BVH's own frames."""

    path: Path
    skeleton: Skeleton
    character: Character | None = None
    motion: Motion | None = None
    bvh_channels: tuple[tuple[str, ...], ...] | None = None
    unit: str = "m"
    bvh_positions: PositionChoice | None = None


def _suffix(path: Path, allowed: tuple[str, ...], what: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in allowed:
        raise InputError(f"unsupported {what} format {suffix or '(none)'}; use one of {', '.join(allowed)}", path)
    check_input_file(path)
    return suffix


def _attribute(exc: InputError, path: Path) -> InputError:
    return exc.with_path(path)


def load_clip(
    path: str | Path, units: str | float = "auto", animation: int | str = 0, fps: float | None = None,
    bvh_positions: str = "auto",
) -> LoadedClip:
    """Read a source clip (``.bvh``, ``.glb``, ``.gltf``, ``.fbx``); every error names the file.

    ``bvh_positions`` (``auto``, ``absolute``, ``relative``) applies to BVH files only.
    """
    path = Path(path)
    suffix = _suffix(path, MOTION_SUFFIXES, "motion")
    try:
        if suffix == ".bvh":
            clip = read_bvh(path, units, bvh_positions)
            return LoadedClip(path, clip.skeleton, clip.motion, clip.channels, clip.unit, clip.positions)
        if suffix == ".fbx":
            fbx = read_fbx(path, animation, fps, with_mesh=False)
            if fbx.motion is None:
                raise NoAnimationError("the file has no animation", path)
            return LoadedClip(path, fbx.skeleton, fbx.motion, unit=unit_name(fbx.unit_m))
        rig, motion = read_gltf_motion(path, animation, fps)
        return LoadedClip(path, rig.skeleton, motion)
    except InputError as exc:
        raise _attribute(exc, path) from None


def load_target(path: str | Path, units: str | float = "auto", bvh_positions: str = "auto") -> LoadedTarget:
    """Read a target: a skinned ``.glb``/``.gltf``/``.fbx`` character, or a ``.bvh`` skeleton (no mesh)."""
    path = Path(path)
    suffix = _suffix(path, TARGET_SUFFIXES, "target")
    try:
        if suffix == ".bvh":
            clip = read_bvh(path, units, bvh_positions)
            return LoadedTarget(path, clip.skeleton, None, clip.motion, clip.channels, clip.unit, clip.positions)
        if suffix == ".fbx":
            fbx = read_fbx(path, animation=None)
            return LoadedTarget(path, fbx.skeleton, fbx.character)
        try:
            character = read_gltf_character(path)
        except NoSkinnedMeshError:
            rig = read_gltf_skeleton(path)
            return LoadedTarget(path, rig.skeleton)
        return LoadedTarget(path, character.skeleton, character)
    except InputError as exc:
        raise _attribute(exc, path) from None
