"""``refm study --summarise RATINGS.csv KEY.json``: mean ranks per method and criterion, with intervals.

Ratings are the page's CSV export (``rater,study,item,criterion,option,rank``;
the files of several raters may be concatenated, one header each or one in
all). Each rating is looked up in the key: its study id must be the key's,
its item, option and criterion the key's, its rank 1..(options of the item),
and a rater ranks an item's option once per criterion. A method's mean rank
(1 is best) comes with a 95% bootstrap interval that resamples items (the
ratings of one item are not independent: ``dataset.cluster_bootstrap``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from refm_opt.errors import InputError

from evaluation.dataset import cluster_bootstrap

COLUMNS = ("rater", "study", "item", "criterion", "option", "rank")


def read_key(path: Path) -> dict:
    """The study key written by ``refm study``."""
    try:
        key = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the study key: {exc}", path) from None
    if not isinstance(key, dict) or not {"study_id", "criteria", "items"} <= set(key):
        raise InputError("not a refm study key (needs study_id, criteria, items)", path)
    return key


def read_ratings(path: Path, key: dict) -> list[dict]:
    """The ratings of ``path`` checked against ``key`` (module notes): dicts with method and an int rank."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the ratings: {exc}", path) from None
    out, seen = [], set()
    for n, row in enumerate(csv.reader(lines), start=1):
        if not row or row == list(COLUMNS):
            continue
        where = f"line {n}"
        if len(row) != len(COLUMNS):
            raise InputError(f"expected {len(COLUMNS)} columns ({','.join(COLUMNS)}), found {len(row)}", path, where)
        r = dict(zip(COLUMNS, (c.strip() for c in row)))
        if r["study"] != key["study_id"]:
            raise InputError(f"ratings of study {r['study']!r}, the key is of study {key['study_id']!r}", path, where)
        options = key["items"].get(r["item"], {}).get("options")
        if options is None:
            raise InputError(f"item {r['item']!r} is not in the key", path, where)
        if r["option"] not in options:
            raise InputError(f"item {r['item']} has no option {r['option']!r}", path, where)
        if r["criterion"] not in key["criteria"]:
            raise InputError(f"unknown criterion {r['criterion']!r} (the key's: {', '.join(key['criteria'])})", path, where)
        if not r["rank"].isdigit() or not 1 <= int(r["rank"]) <= len(options):
            raise InputError(f"rank {r['rank']!r} is not in 1..{len(options)}", path, where)
        ident = (r["rater"], r["item"], r["criterion"], r["option"])
        if ident in seen:
            raise InputError(f"rater {r['rater']!r} ranks {r['item']} {r['option']} twice for {r['criterion']}", path, where)
        seen.add(ident)
        out.append({**r, "rank": int(r["rank"]), "method": options[r["option"]]["method"]})
    if not out:
        raise InputError("no ratings", path)
    return out


def summarise(ratings: list[dict], criteria: list[str]) -> list[dict]:
    """Per criterion and method: ratings, items, raters, mean rank and its 95% interval over items."""
    rows = []
    for criterion in criteria:
        of_criterion = [r for r in ratings if r["criterion"] == criterion]
        for method in sorted({r["method"] for r in of_criterion}):
            mine = [r for r in of_criterion if r["method"] == method]
            ranks = np.array([r["rank"] for r in mine], float)
            lo, hi = cluster_bootstrap(ranks, np.array([r["item"] for r in mine]))
            rows.append({"criterion": criterion, "method": method, "ratings": len(mine),
                         "items": len({r["item"] for r in mine}), "raters": len({r["rater"] for r in mine}),
                         "mean_rank": float(ranks.mean()), "interval": [lo, hi]})
    return rows


def summary_table(rows: list[dict]) -> str:
    """Markdown of ``summarise``'s rows."""
    lines = ["| criterion | method | ratings | items | raters | mean rank [95% interval] |", "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lo, hi = r["interval"]
        lines.append(f"| {r['criterion']} | {r['method']} | {r['ratings']} | {r['items']} | {r['raters']} | "
                     f"{r['mean_rank']:.2f} [{lo:.2f}, {hi:.2f}] |")
    return "\n".join(lines)
