"""Rig types: a skeleton with its mapping (and mesh, motion), and a source-target pair with reference poses.

Every stage after reading works on these: initialisers (``refm_opt.retarget``), refiners, report hooks.
"""

from __future__ import annotations

from dataclasses import dataclass

from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.reference_pose import (
    ReferencePose,
    choose_base_pose,
    direction_children,
    faced_pose,
    reference_pose,
    swung_bones,
)
from refm_opt.skeleton import Character, Motion, Skeleton


@dataclass(frozen=True)
class Rig:
    """A skeleton with its mapping, and optionally a mesh and a motion (for its base pose).

    Attributes
    ----------
    skeleton : Skeleton
    mapping : RigMapping
    character : Character or None (targets with a mesh)
    motion : Motion or None (the source clip, or a target BVH's own frames)
    path : str or None, the file it came from (for messages)
    """

    skeleton: Skeleton
    mapping: RigMapping
    character: Character | None = None
    motion: Motion | None = None
    path: str | None = None


@dataclass(frozen=True)
class RigPair:
    """Source and target rigs with their reference poses for one retargeting."""

    source: Rig
    target: Rig
    source_ref: ReferencePose
    target_ref: ReferencePose

    @property
    def hips_ratio(self) -> float:
        """Target / source hips height above the feet in the reference poses (how the root path scales)."""
        return self.target_ref.hips_height / self.source_ref.hips_height


def prepare_pair(source: Rig, target: Rig, source_base: str = "auto", target_base: str = "auto",
                 align: str = "swing") -> RigPair:
    """Reference poses of both rigs, with bone directions taken from joints both rigs have.

    ``source_base`` and ``target_base`` choose each base pose (``"auto"``,
    ``"rest"`` or ``"first"``; see ``choose_base_pose``); ``align`` how the
    references are made from them (``reference_pose.ALIGNMENTS``).
    """
    dirs = direction_children(source.mapping, target.mapping)
    bases = [choose_base_pose(rig.skeleton, rig.mapping, rig.motion, policy)
             for rig, policy in ((source, source_base), (target, target_base))]
    faced = [(faced_pose(rig.skeleton, rig.mapping, local, root)[0], rig.mapping)
             for rig, (local, root, _) in zip((source, target), bases)]
    swung = swung_bones(faced[0], faced[1], dirs, align)
    made = "swing" if swung is None else align
    refs = [reference_pose(rig.skeleton, rig.mapping, dirs, local, root, name, rig.path, swung, made)
            for rig, (local, root, name) in zip((source, target), bases)]
    return RigPair(source, target, refs[0], refs[1])
