"""Markdown tables of result rows (the scripts' human-readable output beside their JSON lines)."""

from __future__ import annotations


def markdown_table(rows: list[dict], cols: tuple[str, ...]) -> str:
    """A markdown table of ``rows``' ``cols``: the first column left-aligned, floats to 4 decimals, missing blank."""
    lines = ["| " + " | ".join(cols) + " |", "|---|" + "---:|" * (len(cols) - 1)]
    for r in rows:
        lines.append("| " + " | ".join("" if r.get(c) is None else (f"{r[c]:.4f}" if isinstance(r[c], float) else str(r[c]))
                                       for c in cols) + " |")
    return "\n".join(lines)
