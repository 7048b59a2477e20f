"""Map a rig's joints onto the canonical 65-joint topology.

The scheme (Mixamo, Unreal/Quaternius, CMU, Reallusion CC_Base, MPFB2) is
chosen by which built-in table matches the most joint names; a user mapping
file (TOML) overrides or extends it::

    scheme = "unreal"            # optional: force a built-in table
    [joints]                     # canonical name = the rig's joint name
    Hips = "pelvis_jnt"
    LeftHand = "wrist_L"

End joints and finger tips that no table names (``HeadTop_End``,
``*Toe_End``, ``*Hand*4``) are taken from the mapped parent's only leaf
child when it has a non-zero offset (BVH End Sites, glTF leaf bones).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refm_opt.canonical import REQUIRED, topology
from refm_opt.errors import InputError
from refm_opt.io.toml_file import read_toml
from refm_opt.mapping.name_tables import SCHEMES, normalise_name
from refm_opt.skeleton import Skeleton


@dataclass(frozen=True)
class RigMapping:
    """Which rig joint plays each canonical joint.

    Attributes
    ----------
    scheme : str
        Name table used (or ``"user"`` when a mapping file forced every joint).
    to_rig : (65,) int
        Rig joint index per canonical joint, ``-1`` where missing.
    rig_names : tuple of str
        The rig's joint names (for reports).
    """

    scheme: str
    to_rig: np.ndarray
    rig_names: tuple[str, ...]

    @property
    def mapped(self) -> dict[str, str]:
        """Canonical name -> rig joint name, for mapped joints."""
        names = topology().names
        return {names[c]: self.rig_names[j] for c, j in enumerate(self.to_rig) if j >= 0}

    @property
    def missing(self) -> list[str]:
        """Canonical joints the rig does not have."""
        names = topology().names
        return [names[c] for c, j in enumerate(self.to_rig) if j < 0]

    @property
    def extra(self) -> list[str]:
        """Rig joints that play no canonical role (carried through unchanged)."""
        used = set(int(j) for j in self.to_rig if j >= 0)
        return [n for j, n in enumerate(self.rig_names) if j not in used]

    def rig_index(self, canonical_name: str) -> int:
        """Rig joint index of a canonical joint, ``-1`` if missing."""
        return int(self.to_rig[topology().index[canonical_name]])

    def rig_indices(self, canonical_names) -> list[int]:
        """Rig joint indices of those of ``canonical_names`` the rig has, in their order."""
        return [j for j in (self.rig_index(n) for n in canonical_names) if j >= 0]

    def report(self) -> dict:
        """JSON-ready summary: ``scheme``, ``mapped`` (canonical -> rig), ``missing``, ``extra``."""
        return {"scheme": self.scheme, "mapped": self.mapped, "missing": self.missing, "extra": self.extra}


def _match(skeleton: Skeleton, table: dict[str, list[str]]) -> dict[str, int]:
    by_norm: dict[str, int] = {}
    for j, n in enumerate(skeleton.names):
        if not skeleton.is_end[j]:
            by_norm.setdefault(normalise_name(n), j)
    out = {}
    used: set[int] = set()
    for canon, candidates in table.items():
        for cand in candidates:
            j = by_norm.get(normalise_name(cand))
            if j is not None and j not in used:
                out[canon] = j
                used.add(j)
                break
    return out


def _read_user_file(path: str | Path, skeleton: Skeleton) -> tuple[str | None, dict[str, int]]:
    path = Path(path)
    data = read_toml(path, "mapping file")
    scheme = data.get("scheme")
    if scheme is not None and scheme not in SCHEMES:
        raise InputError(f"unknown scheme {scheme!r}; known: {sorted(SCHEMES)}", path, "key 'scheme'")
    joints = data.get("joints", {})
    if not isinstance(joints, dict):
        raise InputError("[joints] must be a table of canonical = rig joint name", path)
    topo = topology()
    out = {}
    for canon, rig_name in joints.items():
        if canon not in topo.index:
            raise InputError(f"{canon!r} is not a canonical joint name (see mixamo65.tsv)", path, f"key 'joints.{canon}'")
        if not isinstance(rig_name, str) or rig_name not in skeleton.index:
            raise InputError(f"the rig has no joint named {rig_name!r}", path, f"key 'joints.{canon}'")
        out[canon] = skeleton.index[rig_name]
    return scheme, out


def _fill_end_joints(skeleton: Skeleton, to_rig: np.ndarray) -> None:
    topo = topology()
    used = set(int(j) for j in to_rig if j >= 0)
    scale = max(float(np.linalg.norm(skeleton.offsets, axis=1).max()), 1e-9)
    for c in range(len(topo)):
        if to_rig[c] >= 0 or topo.children[c]:
            continue
        parent_rig = to_rig[topo.parents[c]]
        if parent_rig < 0:
            continue
        leaves = [k for k in skeleton.children[parent_rig] if not skeleton.children[k] and k not in used]
        if len(skeleton.children[parent_rig]) == 1 and len(leaves) == 1:
            k = leaves[0]
            if np.linalg.norm(skeleton.offsets[k]) > 1e-4 * scale:
                to_rig[c] = k
                used.add(k)


def map_rig(
    skeleton: Skeleton, mapping_file: str | Path | None = None, source: str | Path | None = None, strict: bool = True,
) -> RigMapping:
    """Map ``skeleton`` onto the canonical topology.

    Parameters
    ----------
    skeleton : the rig.
    mapping_file : optional TOML file (see module notes).
    source : the rig's file, named in errors.
    strict : raise when a required joint is missing or the hierarchy disagrees (False: return what was found,
        for ``refm map`` to write out).

    Raises
    ------
    InputError when a required joint (hips, head, arm and leg chains) cannot
    be found, listing what is missing and the rig's joint names.
    """
    user_scheme, user = (None, {}) if mapping_file is None else _read_user_file(mapping_file, skeleton)
    if user_scheme is not None:
        scheme = user_scheme
        auto = _match(skeleton, SCHEMES[scheme])
    else:
        scored = [(len(_match(skeleton, table)), -k, name) for k, (name, table) in enumerate(SCHEMES.items())]
        _, _, scheme = max(scored)
        auto = _match(skeleton, SCHEMES[scheme])
    topo = topology()
    to_rig = -np.ones(len(topo), dtype=np.int64)
    taken = set(user.values())
    for canon, j in auto.items():
        if canon not in user and j not in taken:
            to_rig[topo.index[canon]] = j
    for canon, j in user.items():
        to_rig[topo.index[canon]] = j
    _fill_end_joints(skeleton, to_rig)
    mapping = RigMapping(scheme if not user or auto else "user", to_rig, skeleton.names)
    missing = [n for n in REQUIRED if mapping.rig_index(n) < 0]
    if not strict:
        return mapping
    if missing:
        shown = ", ".join(skeleton.names[:40]) + (" ..." if skeleton.num_joints > 40 else "")
        raise InputError(
            f"cannot map the rig onto the canonical skeleton: no joint found for {missing} "
            f"(best name table: {scheme}); the rig's joints are: {shown}. "
            "Pass a mapping file (--map FILE) naming them.",
            source,
        )
    _check_hierarchy(skeleton, mapping, source)
    return mapping


def _check_hierarchy(skeleton: Skeleton, mapping: RigMapping, source) -> None:
    """Each mapped canonical joint must descend from its mapped canonical parent.

    The hips' children are exempt: rigs often hang the legs and the spine
    from separate pelvis and waist bones below a common root.
    """
    topo = topology()
    for c in range(1, len(topo)):
        j = mapping.to_rig[c]
        if j < 0 or topo.parents[c] == 0:
            continue
        p = topo.parents[c]
        while p >= 0 and mapping.to_rig[p] < 0:
            p = topo.parents[p]
        if p < 0:
            continue
        anc, k = int(mapping.to_rig[p]), int(j)
        while k >= 0 and k != anc:
            k = int(skeleton.parents[k])
        if k != anc:
            raise InputError(
                f"joint {skeleton.names[j]!r} (as {topo.names[c]}) is not below {skeleton.names[anc]!r} "
                f"(as {topo.names[p]}): check the mapping",
                source,
                f"joint {skeleton.names[j]!r}",
            )
