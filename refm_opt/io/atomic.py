"""Atomic output: write to a temporary file beside the target, then rename.

A failure half-way leaves no partly written output and never touches an
existing file of the same name until the new content is complete.
``atomic_write_all`` extends this to several files (a motion and its
report): nothing is renamed into place until every file is written.
Output paths that cannot be written (a read-only folder, a path under a
regular file, a path naming a folder, ``/proc``) raise ``InputError``
naming the path.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

from refm_opt.errors import InputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _temporary_beside(path: Path) -> tuple[int, str]:
    """A new temporary file (descriptor, name) in ``path``'s folder, which is created if missing."""
    if path.is_dir():
        raise InputError("the output names a folder; give a file name", path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise InputError(f"cannot write here: {exc.strerror or exc}", path) from None


def _discard(tmp: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)


@contextlib.contextmanager
def _staged(path: str | Path, mode: str = "w", **kwargs) -> Iterator[tuple[IO, str]]:
    """A temporary file beside ``path`` opened for writing, closed with usual permissions; removed on failure."""
    path = Path(path)
    fd, tmp = _temporary_beside(path)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh, tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; give the usual permissions
    except OSError as exc:
        _discard(tmp)
        raise InputError(f"cannot write: {exc.strerror or exc}", path) from None
    except BaseException:
        _discard(tmp)
        raise


def _replace(tmp: str, path: Path) -> None:
    try:
        os.replace(tmp, path)
    except OSError as exc:
        _discard(tmp)
        raise InputError(f"cannot write: {exc.strerror or exc}", path) from None


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file for writing that replaces ``path`` when the block succeeds.

    Parameters
    ----------
    path : output path; its folder is created if missing.
    mode : ``"w"`` (text) or ``"wb"`` (binary).
    """
    path = Path(path)
    with _staged(path, mode, **kwargs) as (fh, tmp):
        yield fh
    _replace(tmp, path)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def atomic_write_all(files: dict[Path, bytes]) -> None:
    """Write every file of ``files`` (path -> content) or none of them.

    Each is written to a temporary file beside it; they are renamed into
    place only once all are written, so a failing second file (a report in
    a read-only folder) leaves the first (the motion) unwritten too.
    """
    staged: list[tuple[str, Path]] = []
    try:
        for path, data in files.items():
            with _staged(path, "wb") as (fh, tmp):
                fh.write(data)
            staged.append((tmp, Path(path)))
        while staged:
            tmp, path = staged.pop(0)
            _replace(tmp, path)
    finally:
        for tmp, _ in staged:
            _discard(tmp)
