"""How the evaluation scripts end: ``run_script(main)`` prints a bad-input error in one line (exit 2)."""

from __future__ import annotations

import sys
from collections.abc import Callable

from refm_opt.errors import InputError

EXIT_BAD_INPUT = 2


def run_script(main: Callable[[], int | None]) -> None:
    """Run a script's ``main`` and exit with its status; an ``InputError`` (e.g. no shared data) is one line."""
    try:
        status = main()
    except InputError as exc:
        print(f"{sys.argv[0]}: error: {exc}", file=sys.stderr)
        status = EXIT_BAD_INPUT
    raise SystemExit(status or 0)
