"""Progress bars for long work (tqdm), silenced everywhere by ``refm -q`` (``set_quiet``)."""

from __future__ import annotations

_QUIET = False


def set_quiet(quiet: bool) -> None:
    """Switch every progress bar made by ``progress_bar`` off (True) or back on."""
    global _QUIET
    _QUIET = bool(quiet)


def progress_bar(**kwargs):
    """A ``tqdm`` bar with ``kwargs`` (``disable`` included), disabled while quiet."""
    from tqdm import tqdm

    kwargs["disable"] = _QUIET or kwargs.get("disable", False)
    return tqdm(**kwargs)
