"""The evaluation package's section of a ``refm batch`` summary: means with 95% intervals over characters.

For each method and metric of the batch's rows, the mean over its items and
a 95% cluster-bootstrap interval that resamples target characters
(``dataset.cluster_bootstrap``; the items of one character are not
independent), and, with several methods, the paired deltas against the
first one (``dataset.paired_deltas``).
"""

from __future__ import annotations

import numpy as np

from evaluation.dataset import cluster_bootstrap, deltas_table, paired_deltas

METRICS = ("pen_limb", "pen_strict", "curv", "sem_sim", "foot_skate", "time_s")


def interval_table(rows: list[dict], metrics: tuple[str, ...] = METRICS) -> str:
    """Markdown: per method, each metric's mean and [2.5%, 97.5%] bootstrap interval over characters."""
    ok = [r for r in rows if r.get("ok")]
    shown = [m for m in metrics if any(r.get(m) is not None for r in ok)]
    lines = ["| method | n | characters | " + " | ".join(shown) + " |", "|---|---:|---:|" + "---:|" * len(shown)]
    for method in dict.fromkeys(r["method"] for r in ok):
        group = [r for r in ok if r["method"] == method]
        cells = []
        for m in shown:
            pairs = [(r["target"], r[m]) for r in group if r.get(m) is not None]
            if not pairs:
                cells.append("")
                continue
            values = np.array([v for _, v in pairs], dtype=float)
            lo, hi = cluster_bootstrap(values, np.array([t for t, _ in pairs]))
            cells.append(f"{values.mean():.4f} [{lo:.4f}, {hi:.4f}]")
        lines.append(f"| {method} | {len(group)} | {len({r['target'] for r in group})} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def batch_summary(rows: list[dict]) -> str:
    """The markdown sections (module notes)."""
    text = "## Per method, 95% bootstrap intervals over characters\n\n" + interval_table(rows)
    methods = list(dict.fromkeys(r["method"] for r in rows if r.get("ok")))
    if len(methods) > 1:
        deltas = [d for m in METRICS[:-1] for d in paired_deltas(rows, methods[0], m)]
        if deltas:
            text += f"\n\n## Paired deltas vs {methods[0]} (95% cluster bootstrap over characters)\n\n" + deltas_table(deltas)
    return text
