"""The config hash of a batch item: an unchanged item is skipped when its batch runs again.

The hash covers what makes an item's output: the bytes of its source and
target files, its method and options, the batch settings that change
results (output format, window length, metrics level), the code
(``refm_opt`` version and a digest of its sources) and the versions the
plugins declare (``Registry.versions``: the semantic encoder's and the
refinement field's digests, and digests of the plugin packages' code,
which computes the learned refinement and the report metrics). Each file
is read once per batch.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

from refm_opt.batch.items import BatchItem
from refm_opt.plugins import registry
from refm_opt.digests import file_digest, source_digest


def _digest_once(path: Path, cache: dict[Path, str]) -> str:
    """``file_digest`` of a file, remembered in ``cache``."""
    if path not in cache:
        cache[path] = file_digest(path)
    return cache[path]


@lru_cache(maxsize=1)
def code_version() -> str:
    """``refm_opt`` version and a digest of its Python sources and data files."""
    import refm_opt

    return f"{refm_opt.__version__}+{source_digest(Path(refm_opt.__file__).parent)}"


def item_hash(item: BatchItem, settings: dict, digests: dict[Path, str]) -> str:
    """The config hash (hex) of ``item`` under the batch ``settings`` (module notes)."""
    payload = {
        "source": _digest_once(item.source, digests),
        "target": _digest_once(item.target, digests),
        "method": item.method,
        "options": list(item.options),
        "settings": settings,
        "code": code_version(),
        "models": dict(sorted(registry().versions.items())),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
