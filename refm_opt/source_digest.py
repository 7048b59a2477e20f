"""Digests of code: a package folder's sources and data files, for batch config hashes and plugin versions."""

from __future__ import annotations

import hashlib
from pathlib import Path

SUFFIXES = (".py", ".tsv", ".json")  # sources and the small data files that change results


def source_digest(root: Path) -> str:
    """The first 16 hex digits of the SHA-256 over every ``SUFFIXES`` file under ``root`` (relative path, then
    bytes, in sorted path order)."""
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in SUFFIXES):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]
