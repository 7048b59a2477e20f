"""Errors for bad input: every message names the file and the place in it."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Input that cannot be used, with the file and the place (line, joint, frame) named.

    Parameters
    ----------
    message : str
        What is wrong, quoting the offending value.
    path : str or Path, optional
        The file the input came from.
    where : str, optional
        The place inside it, e.g. ``"line 12"``, ``"joint 'LeftArm'"``, ``"frame 30"``.
    """

    def __init__(self, message: str, path: str | Path | None = None, where: str | None = None):
        self.path = None if path is None else str(path)
        self.where = where
        self.detail = message
        prefix = ""
        if self.path:
            prefix = self.path
            if where:
                prefix += f", {where}"
            prefix += ": "
        elif where:
            prefix = f"{where}: "
        super().__init__(prefix + message)

    def with_path(self, path: str | Path) -> "InputError":
        """The same error attributed to ``path`` (when it was raised without one)."""
        if self.path is not None:
            return self
        return type(self)(self.detail, path, self.where)


class NoAnimationError(InputError):
    """A readable file that holds no animation (a character or a bare skeleton), where a clip was asked for."""


class NoSkinnedMeshError(InputError):
    """A readable glTF file that holds no skinned mesh (a skeleton or a clip), where a character was asked for."""
