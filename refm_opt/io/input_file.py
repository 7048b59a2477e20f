"""Input files: checked to be readable regular files before any reader opens them.

A folder, FIFO, device or socket given as input is named as such (a FIFO
would block a reader forever); a missing file is "no such file".
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from refm_opt.errors import InputError


def check_input_file(path: str | Path) -> Path:
    """``path`` as a ``Path`` if it names an existing regular file; else ``InputError`` saying what it is.

    Never opens the file, so a FIFO is refused without blocking.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError("no such file", path) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path) from None
    if stat.S_ISDIR(mode):
        raise InputError("is a folder, not a file", path)
    if not stat.S_ISREG(mode):
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "a device"
        raise InputError(f"is {kind}, not a regular file", path)
    return path


def read_input_bytes(path: str | Path) -> bytes:
    """The bytes of a regular input file (``check_input_file`` first); read errors become ``InputError``."""
    path = check_input_file(path)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path) from None


def read_input_lines(path: str | Path) -> list[str]:
    """The lines of a regular input text file (UTF-8, a leading byte order mark dropped as Windows editors
    write one, undecodable bytes replaced; ``\n``, ``\r\n`` or ``\r`` ends a line), read line by line so that
    no copy of the whole text is held beside the list."""
    path = check_input_file(path)
    try:
        with path.open(encoding="utf-8-sig", errors="replace", newline=None) as fh:
            return [line.rstrip("\n") for line in fh]
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path) from None


def read_input_text(path: str | Path, what: str = "file") -> str:
    """The text of a regular input file in UTF-8 (``read_input_bytes`` first), a leading byte order mark dropped
    (Windows editors and Excel's "CSV UTF-8" write one); invalid UTF-8 is an ``InputError`` naming the byte."""
    data = read_input_bytes(path)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"the {what} is not UTF-8 text ({exc.reason})", path, f"byte {exc.start}") from None

