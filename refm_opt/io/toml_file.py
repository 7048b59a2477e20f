"""Reading TOML files (mappings, configurations, batch lists) with errors that name the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.input_file import read_input_text


def read_toml(path: str | Path, what: str = "file") -> dict:
    """Parse a TOML file (UTF-8, a leading byte order mark dropped).

    Raises
    ------
    InputError naming the file (``what`` in the message) when it is missing, not a regular file (a FIFO is
    refused without blocking), unreadable, not UTF-8 (with the byte) or malformed TOML.
    """
    path = Path(path)
    text = read_input_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"malformed TOML ({exc})", path) from None
