"""Saved rig mappings: the TOML file ``refm map`` writes for the user to check and edit.

Every canonical joint is listed in topology order under ``[joints]``:
mapped ones as ``Canonical = "rig joint"``, missing ones commented out with
up to three candidates (rig joints that no canonical joint took, below the
mapped canonical parent, most similar names first)::

    # refm mapping for clip.bvh (scheme detected: cmu); edit and pass with --map / --target-map
    [joints]
    Hips = "Hips"
    # LeftHandThumb4 = ""   # missing; candidates: "LThumb_End"

``map_rig`` reads it back (a file listing every mapped joint reproduces the
mapping exactly).
"""

from __future__ import annotations

import difflib
import json

from refm_opt.canonical import topology
from refm_opt.mapping.name_tables import normalise_name
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Skeleton

MAX_CANDIDATES = 3


def _toml_string(text: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's for these characters)."""
    return json.dumps(text, ensure_ascii=False)


def candidates(skeleton: Skeleton, mapping: RigMapping, canonical: int) -> list[str]:
    """Unused rig joints that could play canonical joint ``canonical``: below its mapped ancestor, by name similarity."""
    topo = topology()
    used = set(int(j) for j in mapping.to_rig if j >= 0)
    p = topo.parents[canonical]
    while p >= 0 and mapping.to_rig[p] < 0:
        p = topo.parents[p]
    anchor = int(mapping.to_rig[p]) if p >= 0 else -1
    pool = []
    for j in range(skeleton.num_joints):
        if j in used:
            continue
        k = j
        while k >= 0 and k != anchor:
            k = int(skeleton.parents[k])
        if anchor < 0 or k == anchor:
            pool.append(j)
    want = normalise_name(topo.names[canonical])
    ranked = sorted(pool, key=lambda j: -difflib.SequenceMatcher(None, want, normalise_name(skeleton.names[j])).ratio())
    return [skeleton.names[j] for j in ranked[:MAX_CANDIDATES]]


def mapping_toml(skeleton: Skeleton, mapping: RigMapping, source: str = "") -> str:
    """The TOML text of ``mapping`` for ``skeleton`` (see the module notes)."""
    topo = topology()
    lines = [f"# refm mapping for {source or 'the rig'} (scheme detected: {mapping.scheme}); "
             "edit and pass with --map / --target-map",
             "# canonical joint = the rig's joint; a commented line is a joint the rig lacks (allowed for fingers and ends)",
             "[joints]"]
    for c, name in enumerate(topo.names):
        j = int(mapping.to_rig[c])
        if j >= 0:
            lines.append(f"{name} = {_toml_string(skeleton.names[j])}")
            continue
        found = candidates(skeleton, mapping, c)
        hint = f"candidates: {', '.join(_toml_string(n) for n in found)}" if found else "no candidate"
        lines.append(f'# {name} = ""   # missing; {hint}')
    return "\n".join(lines) + "\n"
