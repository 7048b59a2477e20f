"""Named pipeline stages: a small registry per kind (``--init``, ``--refine``), one signature per kind.

``pipeline`` registers the initialisers ``(pair, canonical source motion, options) -> target motion`` and
the refiners ``(pair, initial target motion, options) -> (motion, report dict)``; a name the registry does
not hold is an ``InputError`` listing the known ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from refm_opt.errors import InputError

Stage = TypeVar("Stage", bound=Callable)


class StageRegistry(Generic[Stage]):
    """Stages of one kind by name, e.g. ``REFINERS = StageRegistry("--refine")``."""

    def __init__(self, option: str):
        self.option = option
        self._stages: dict[str, Stage] = {}

    def register(self, name: str) -> Callable[[Stage], Stage]:
        """Decorator: register the function under ``name`` (once)."""
        def add(stage: Stage) -> Stage:
            if name in self._stages:
                raise ValueError(f"{self.option} {name!r} is registered twice")
            self._stages[name] = stage
            return stage
        return add

    def __getitem__(self, name: str) -> Stage:
        if name not in self._stages:
            raise InputError(f"unknown {self.option} {name!r}; known: {', '.join(self.names())}")
        return self._stages[name]

    def __contains__(self, name: str) -> bool:
        return name in self._stages

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._stages)
