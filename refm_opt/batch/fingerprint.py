"""The config hash of a batch item: an unchanged item is skipped when its batch runs again.

The hash covers what makes an item's output: the bytes of its source and
target files, its method and options, the batch settings that change
results (output format, window length, metrics level), the code
(``refm_opt`` version and a digest of its sources) and the model versions
the plugins declare (``Registry.versions``, e.g. the semantic encoder's
digest). Each file is read once per batch.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

from refm_opt.batch.items import BatchItem
from refm_opt.plugins import registry


def file_digest(path: Path, cache: dict[Path, str]) -> str:
    """SHA-256 of a file's bytes, remembered in ``cache``."""
    if path not in cache:
        h = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        cache[path] = h.hexdigest()
    return cache[path]


@lru_cache(maxsize=1)
def code_version() -> str:
    """``refm_opt`` version and a digest of its Python sources and data files."""
    import refm_opt

    root = Path(refm_opt.__file__).parent
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".tsv", ".json")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return f"{refm_opt.__version__}+{h.hexdigest()[:16]}"


def item_hash(item: BatchItem, settings: dict, digests: dict[Path, str]) -> str:
    """The config hash (hex) of ``item`` under the batch ``settings`` (module notes)."""
    payload = {
        "source": file_digest(item.source, digests),
        "target": file_digest(item.target, digests),
        "method": item.method,
        "options": list(item.options),
        "settings": settings,
        "code": code_version(),
        "models": dict(sorted(registry().versions.items())),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
