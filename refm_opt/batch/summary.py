"""A batch's summary: per-item rows and per-method means (CSV and markdown), and its failures file.

The rows are the latest of each item in ``DIR/batch.jsonl`` whose config
hash is the item's current one, so a resumed batch summarises every item,
those of earlier runs included. Per method: items, failures, mean time and
metrics. Installed plugins add sections (``Registry.summaries``; the
evaluation package: means with 95% bootstrap intervals over characters).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from refm_opt.batch.items import BatchItem
from refm_opt.io.atomic import atomic_write_text
from refm_opt.plugins import registry

COLUMNS = ("item", "source", "target", "method", "ok", "frames", "time_s", "metrics_s", "pen_limb", "pen_strict",
           "pen", "curv", "sem_sim", "foot_skate", "error")
MEANS = ("time_s", "metrics_s", "pen_limb", "pen_strict", "curv", "sem_sim", "foot_skate")


def current_rows(folder: Path, items: list[BatchItem], hashes: dict[str, str]) -> list[dict]:
    """The latest row of each item in ``folder/batch.jsonl`` with the item's current hash, in item order."""
    latest: dict[str, dict] = {}
    path = folder / "batch.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                if hashes.get(row.get("item")) == row.get("config_hash"):
                    latest[row["item"]] = row
    return [latest[i.name] for i in items if i.name in latest]


def _csv(rows: list[dict], columns: tuple[str, ...]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: r.get(k) for k in columns})
    return buf.getvalue()


def _cell(value) -> str:
    if value is None:
        return ""
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def markdown_table(rows: list[dict], columns: tuple[str, ...]) -> str:
    """A markdown table of ``rows`` with ``columns``."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(r.get(k)) for k in columns) + " |" for r in rows]
    return "\n".join(lines)


def method_means(rows: list[dict]) -> list[dict]:
    """Per method: items, failed, and the mean of each of ``MEANS`` over its successful items."""
    out = []
    for method in dict.fromkeys(r["method"] for r in rows):
        group = [r for r in rows if r["method"] == method]
        ok = [r for r in group if r["ok"]]
        entry = {"method": method, "items": len(group), "failed": len(group) - len(ok)}
        for key in MEANS:
            values = [r[key] for r in ok if r.get(key) is not None]
            entry[key] = float(np.mean(values)) if values else None
        out.append(entry)
    return out


def write_summary(folder: Path, items: list[BatchItem], hashes: dict[str, str]) -> str:
    """Write ``summary.csv`` (per item) and ``summary.md`` (per method and per item); returns the markdown."""
    rows = current_rows(folder, items, hashes)
    means = method_means(rows)
    sections = [("Per method", markdown_table(means, ("method", "items", "failed") + MEANS))]
    for summarise in registry().summaries:
        sections.append(("", summarise(rows)))
    sections.append(("Per item", markdown_table(rows, COLUMNS)))
    text = "\n\n".join(f"## {title}\n\n{body}" if title else body for title, body in sections) + "\n"
    atomic_write_text(folder / "summary.csv", _csv(rows, COLUMNS))
    atomic_write_text(folder / "summary.md", text)
    return text


def write_failures(path: Path, failed: list[dict]) -> None:
    """``failures.csv``: item, source, target, method and message of each failed item of this run (removed when
    none failed)."""
    if not failed:
        path.unlink(missing_ok=True)
        return
    atomic_write_text(path, _csv(failed, ("item", "source", "target", "method", "error")))
