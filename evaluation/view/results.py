"""Which results a page shows: result files named on the command line, or a ``refm batch`` output folder.

A result is a motion on a target character: a GLB or FBX file that holds the
character (what ``refm retarget`` and ``refm batch`` write), or a BVH motion
with the character given by ``--target``. Its report, when one lies beside
it (``<stem>.json``, as ``refm batch`` and ``refm retarget --report`` write),
names the source clip and the target; ``--source`` and ``--target`` fill in
or override what the report does not say. A source the report names that is
no longer there is left out (with a warning): the results still play.

A batch folder's reports are grouped by (source, target): one group per pair,
its results in the batch's method order. A group shows the source skeleton
beside its results.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.loaders import MOTION_SUFFIXES
from refm_opt.methods import method_name

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ResultFile:
    """One result: the motion file, its label (the method, or the file name), and its report (or {})."""

    path: Path
    label: str
    report: dict = field(default_factory=dict, hash=False, compare=False)
    target: Path | None = None  # the character, where the motion file holds none (BVH)


@dataclass(frozen=True)
class ResultGroup:
    """The results of one source clip on one target: shown side by side with one clock."""

    source: Path | None
    results: tuple[ResultFile, ...]
    target: Path | None = None  # the character the results are on, as their reports name it

    @property
    def label(self) -> str:
        """``source -> target`` in file names."""
        target = self.target or self.results[0].target or self.results[0].path
        source = self.source.name if self.source is not None else "(no source)"
        return f"{source} -> {Path(target).name}"


def _report_beside(path: Path) -> dict:
    """The JSON report with ``path``'s stem beside it, or {} (unreadable reports are an error)."""
    report = path.with_suffix(".json")
    if not report.is_file():
        return {}
    try:
        data = json.loads(report.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the report beside the result: {exc}", report) from None
    if not isinstance(data, dict):
        raise InputError("the report is not a JSON object", report)
    return data


def _method(report: dict) -> str | None:
    """The method a report names (``init+refine``), or None."""
    return method_name(report["init"], report.get("refine")) if "init" in report else None


def _path_in_report(report: dict, key: str, report_dir: Path) -> Path | None:
    """A path the report names, relative paths taken from the current folder and then the report's."""
    value = report.get(key)
    if not isinstance(value, str) or not value:
        return None
    p = Path(value)
    if p.is_absolute() or p.exists():
        return p
    beside = report_dir / p
    return beside if beside.exists() else p


def _source_named(report: dict, report_dir: Path) -> Path | None:
    """The source clip a report names, or None (with a warning) when that file is not there any more."""
    source = _path_in_report(report, "source", report_dir)
    if source is not None and not source.is_file():
        log.warning("%s: the source clip %s the report names is missing; shown without it", report_dir, source)
        return None
    return source


def _checked_source(source: Path | None) -> Path | None:
    if source is not None and not source.is_file():
        raise InputError("no such source clip (--source)", source)
    return source


def result_file(path: Path, target: Path | None = None) -> ResultFile:
    """A result file with its report and label; ``target`` overrides the report's target."""
    if not path.is_file():
        raise InputError("no such result file", path)
    if path.suffix.lower() not in MOTION_SUFFIXES:
        raise InputError(f"a result must be one of {', '.join(MOTION_SUFFIXES)}", path)
    report = _report_beside(path)
    if target is None and path.suffix.lower() == ".bvh":
        target = _path_in_report(report, "target", path.parent)
        if target is None:
            raise InputError("a BVH result needs its character: give --target", path)
    label = _method(report) or path.stem
    return ResultFile(path, label, report, target)


def groups_from_files(paths: list[Path], source: Path | None, target: Path | None) -> list[ResultGroup]:
    """One group of the given results; the source is ``source`` or the one the first report names."""
    results = [result_file(p, target) for p in paths]
    source = _checked_source(source) or _source_named(results[0].report, results[0].path.parent)
    named = target or _path_in_report(results[0].report, "target", results[0].path.parent)
    return [ResultGroup(source, tuple(_unique_labels(results)), named)]


def _unique_labels(results: list[ResultFile]) -> list[ResultFile]:
    """Results whose labels repeat get the file name added (two copies of one method from two folders)."""
    labels = [r.label for r in results]
    return [r if labels.count(r.label) == 1 else ResultFile(r.path, f"{r.label} ({r.path.name})", r.report, r.target)
            for r in results]


def groups_from_batch(folder: Path, source: Path | None = None) -> list[ResultGroup]:
    """The (source, target) groups of a ``refm batch`` output folder, in file order.

    Raises
    ------
    InputError when the folder holds no batch item reports.
    """
    grouped: dict[tuple[str, str], list[ResultFile]] = {}
    for report_path in sorted(folder.rglob("*.json")):
        report = _report_beside(report_path)
        output = report.get("output")
        if "batch" not in report or not isinstance(output, str):
            continue  # not an item report (a summary, a user's file)
        motion = Path(output)
        if not motion.is_file():
            motion = report_path.with_suffix(Path(output).suffix)
        if not motion.is_file():
            raise InputError(f"the motion file {output!r} of this report is missing", report_path)
        target = _path_in_report(report, "target", folder) if motion.suffix.lower() == ".bvh" else None
        item = ResultFile(motion, _method(report) or motion.stem, report, target)
        grouped.setdefault((str(report.get("source")), str(report.get("target"))), []).append(item)
    if not grouped:
        raise InputError("no refm batch item reports (*.json with an 'output') in this folder", folder)
    groups = []
    source = _checked_source(source)
    for (src, tgt), results in grouped.items():
        src_path = source or _source_named({"source": src}, folder)
        tgt_path = _path_in_report({"target": tgt}, "target", folder)
        groups.append(ResultGroup(src_path, tuple(_unique_labels(results)), tgt_path))
    return groups


def find_groups(inputs: list[Path], source: Path | None = None, target: Path | None = None) -> list[ResultGroup]:
    """The groups a page shows: a batch folder's, or one group of the given result files."""
    folders = [p for p in inputs if p.is_dir()]
    if folders:
        if len(inputs) != 1:
            raise InputError("give one batch output folder or result files, not both", folders[0])
        return groups_from_batch(folders[0], source)
    return groups_from_files(inputs, source, target)
