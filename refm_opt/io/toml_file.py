"""Reading TOML files with errors that name the file."""

from __future__ import annotations

import tomllib
from pathlib import Path

from refm_opt.errors import InputError


def read_toml(path: str | Path, what: str = "file") -> dict:
    """Parse a TOML file; unreadable or malformed files raise ``InputError`` naming it (``what`` in the message)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read {what} ({exc.strerror})", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"malformed TOML ({exc})", path) from None
