"""``refm study``: the report's user study as a page anyone can run, and the key that stays out of it.

Each item is one (source, target) group with at least two results. The
page shows the source and the results in an order drawn per item (seeded),
labelled A, B, C...; its data holds the item ids, the letters and the
motions, never a method name or a result's file name. The key file maps
every (item, letter) to the method and file; ``study_id`` (a digest of the
key) ties the ratings exported by the page to their key.
"""

from __future__ import annotations

import hashlib
import json
import string

import numpy as np

from refm_opt.errors import InputError

from evaluation.view.panels import PanelBuilder
from evaluation.view.results import ResultGroup

CRITERIA = (
    {"key": "semantic", "title": "semantic fidelity (does it mean what the source means?)"},
    {"key": "plausibility", "title": "physical plausibility (no penetration, no floating or sliding)"},
    {"key": "smoothness", "title": "smoothness (no jitter or pops)"},
)


def study_plan(groups: list[ResultGroup], items: int | None, seed: int) -> tuple[list[tuple[str, ResultGroup, list[int]]], dict]:
    """The items (id, group, result order) and the key (module notes).

    Raises
    ------
    InputError when fewer than one group has two results, or a group has more than 26.
    """
    usable = [g for g in groups if len(g.results) >= 2]
    if not usable:
        raise InputError("a study needs items with at least two results (methods) of one source and target")
    too_many = [g for g in usable if len(g.results) > len(string.ascii_uppercase)]
    if too_many:
        raise InputError(f"{too_many[0].label}: {len(too_many[0].results)} results, at most 26 per item")
    rng = np.random.default_rng(seed)
    if items is not None and items < len(usable):
        usable = [usable[k] for k in sorted(rng.choice(len(usable), size=items, replace=False))]
    plan, key_items = [], {}
    for n, group in enumerate(usable, start=1):
        item_id = f"item-{n:03d}"
        order = [int(k) for k in rng.permutation(len(group.results))]
        plan.append((item_id, group, order))
        key_items[item_id] = {
            "source": None if group.source is None else str(group.source),
            "options": {string.ascii_uppercase[slot]: {"method": group.results[k].label, "file": str(group.results[k].path)}
                        for slot, k in enumerate(order)},
        }
    key = {"seed": seed, "criteria": [c["key"] for c in CRITERIA], "items": key_items}
    key["study_id"] = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return plan, key


def study_data(plan: list[tuple[str, ResultGroup, list[int]]], key: dict, builder: PanelBuilder) -> dict:
    """The page's data: per item its id and panels (source first, then the results in their drawn order)."""
    items = []
    for item_id, group, order in plan:
        ordered = ResultGroup(group.source, tuple(group.results[k] for k in order), group.target)
        labels = [string.ascii_uppercase[slot] for slot in range(len(order))]
        items.append({"id": item_id, "panels": builder.group_panels(ordered, labels, "source", measure=False)})
    return {"mode": "study", "study_id": key["study_id"], "criteria": list(CRITERIA), "items": items}
