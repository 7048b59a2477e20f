"""What a batch does: one item per (source, target, method), from globs or a manifest, with predictable names.

An item's outputs go to ``DIR/<target>/<source>.<method>.<ext>`` and its
report beside them (``.json``), where ``<target>`` and ``<source>`` are the
files' stems (prefixed by their folder's name where two stems collide) and
``<method>`` the method name (``refm_opt.methods``) with ``/`` and ``:``
written ``-``.

A manifest is a CSV file with a header row (``source``, ``target``,
``method`` and any of ``OPTION_KEYS``) or a TOML file with one ``[[item]]``
table per item (the same keys). Relative paths in a manifest are relative
to the manifest's folder.
"""

from __future__ import annotations

import csv
import glob
import io
from dataclasses import dataclass
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.input_file import read_input_text
from refm_opt.io.toml_file import read_toml

OPTION_KEYS = ("fps", "frames", "solver", "steps", "mask", "align", "animation")
FORMATS = ("auto", "glb", "bvh", "fbx")  # output formats (auto: BVH for a BVH target, else GLB)
METRICS = ("none", "fast", "all")  # per-item metrics: none, joint-space only, with the Pen family
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class BatchItem:
    """One retargeting of a batch.

    Attributes
    ----------
    source, target : the clip and the character files.
    method : ``init[+refine][@mask][:free][/align]`` (``refm_opt.methods``).
    options : sorted (key, value) pairs of ``OPTION_KEYS`` from a manifest row, as text.
    name : ``<target>/<source>.<method>`` (module notes), unique in its batch.
    """

    source: Path
    target: Path
    method: str
    options: tuple[tuple[str, str], ...] = ()
    name: str = ""

    def output(self, folder: Path, suffix: str) -> Path:
        """The motion file of this item under ``folder`` with ``suffix`` (``.glb``, ``.bvh``, ``.fbx``)."""
        return folder / f"{self.name}{suffix}"

    def report(self, folder: Path) -> Path:
        """The JSON report of this item under ``folder``."""
        return folder / f"{self.name}.json"


def _expand(patterns: list[str], what: str) -> list[Path]:
    """Files matching ``patterns`` (globs or plain paths), in the given order, each once."""
    out: list[Path] = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern, recursive=True)) if glob.has_magic(pattern) else [pattern]
        files = [Path(m) for m in matches if Path(m).is_file()]
        if not files:
            raise InputError(f"no {what} file matches {pattern!r}")
        out.extend(f for f in files if f not in out)
    return out


def _keys(paths: list[Path]) -> dict[Path, str]:
    """Path -> its name in output paths: the stem, or ``<folder>_<stem>`` where stems collide."""
    stems: dict[str, list[Path]] = {}
    for p in paths:
        stems.setdefault(p.stem, []).append(p)
    out = {}
    for stem, group in stems.items():
        for p in group:
            out[p] = stem if len(group) == 1 else f"{p.parent.name}_{stem}"
    if len(set(out.values())) != len(out):
        clash = sorted(str(p) for p in paths if list(out.values()).count(out[p]) > 1)
        raise InputError(f"files with the same folder and stem cannot share a batch: {', '.join(clash)}")
    return out


def _named(items: list[BatchItem]) -> list[BatchItem]:
    """The items with their ``name`` set (module notes); a name used twice is an error."""
    sources = _keys(list(dict.fromkeys(i.source for i in items)))
    targets = _keys(list(dict.fromkeys(i.target for i in items)))
    out, seen = [], {}
    for item in items:
        method = item.method.replace("/", "-").replace(":", "-")
        options = "".join(f".{k}={v}" for k, v in item.options)
        name = f"{targets[item.target]}/{sources[item.source]}.{method}{options}"
        if name in seen:
            raise InputError(f"the batch holds the item {name} twice")
        seen[name] = item
        out.append(BatchItem(item.source, item.target, item.method, item.options, name))
    return out


def expand_items(sources: list[str], targets: list[str], methods: list[str]) -> list[BatchItem]:
    """Every source x target x method, sources outermost (each clip is read by one worker in turn)."""
    if not methods:
        raise InputError("a batch needs at least one method")
    src, tgt = _expand(sources, "source"), _expand(targets, "target")
    return _named([BatchItem(s, t, m) for s in src for t in tgt for m in methods])


def _row_item(row: dict, base: Path, where: str) -> BatchItem:
    missing = [k for k in ("source", "target") if not str(row.get(k) or "").strip()]
    if missing:
        raise InputError(f"{where} has no {' or '.join(missing)}")
    unknown = sorted(set(row) - {"source", "target", "method", *OPTION_KEYS})
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown}; known: source, target, method, {', '.join(OPTION_KEYS)}")
    options = tuple(sorted((k, str(row[k]).strip()) for k in OPTION_KEYS if str(row.get(k) or "").strip()))
    return BatchItem(_relative_to(base, row["source"]), _relative_to(base, row["target"]),
                     str(row.get("method") or "copy").strip(), options)


def _relative_to(base: Path, value) -> Path:
    p = Path(str(value).strip())
    return p if p.is_absolute() else base / p


def read_manifest(path: str | Path) -> list[BatchItem]:
    """The items of a CSV or TOML manifest (module notes); errors name the file and the row."""
    path = Path(path)
    if not path.exists():
        raise InputError("the manifest does not exist", path)
    base = path.parent
    if path.suffix.lower() == ".csv":
        reader = csv.DictReader(io.StringIO(read_input_text(path, "manifest"), newline=""))
        try:
            rows = list(reader)
        except csv.Error as exc:
            raise InputError(f"malformed CSV ({exc})", path, f"line {reader.line_num + 1}") from None  # the failing record
        items = [_row_item(r, base, f"{path} row {k + 2}") for k, r in enumerate(rows)]
    elif path.suffix.lower() == ".toml":
        data = read_toml(path, "manifest")
        tables = data.get("item", [])
        if not isinstance(tables, list):
            raise InputError("a TOML manifest holds [[item]] tables", path)
        items = [_row_item(t, base, f"{path} item {k + 1}") for k, t in enumerate(tables)]
    else:
        raise InputError(f"unsupported manifest format {path.suffix or '(none)'}; use .csv or .toml", path)
    if not items:
        raise InputError("the manifest lists no item", path)
    for item in items:
        for f in (item.source, item.target):
            if not f.is_file():
                raise InputError(f"{f} does not exist", path)
    return _named(items)
