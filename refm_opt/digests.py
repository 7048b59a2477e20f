"""SHA-256 digests of files and of code (a package folder's sources), for config hashes and model versions."""

from __future__ import annotations

import hashlib
from pathlib import Path

SUFFIXES = (".py", ".tsv", ".json")  # sources and the small data files that change results


def file_digest(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MB blocks."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def source_digest(root: Path) -> str:
    """The first 16 hex digits of the SHA-256 over every ``SUFFIXES`` file under ``root`` (relative path, then
    bytes, in sorted path order)."""
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in SUFFIXES):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]
