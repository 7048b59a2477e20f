"""Named pipeline stages: a small registry per kind (``--init``, ``--refine``), one signature per kind.

``pipeline`` registers the initialisers ``(pair, canonical source motion, options) -> target motion`` and
the refiners ``(pair, initial target motion, options) -> (motion, report dict)``; a name the registry does
not hold is an ``InputError`` listing the known ones. A registry may also hold the stages of the installed
plugins (``extra``, e.g. ``refm_opt.plugins.Registry.refiners``: the learned field's ``--refine learned``),
looked up when first asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from refm_opt.errors import InputError

Stage = TypeVar("Stage", bound=Callable)


class StageRegistry(Generic[Stage]):
    """Stages of one kind by name, e.g. ``REFINERS = StageRegistry("--refine")``; ``extra()`` gives the plugins'
    stages of the kind (name -> stage)."""

    def __init__(self, option: str, extra: Callable[[], dict[str, Stage]] | None = None):
        self.option = option
        self._stages: dict[str, Stage] = {}
        self._extra = extra

    def _all(self) -> dict[str, Stage]:
        return {**(self._extra() if self._extra is not None else {}), **self._stages}

    def register(self, name: str) -> Callable[[Stage], Stage]:
        """Decorator: register the function under ``name`` (once)."""
        def add(stage: Stage) -> Stage:
            if name in self._stages:
                raise ValueError(f"{self.option} {name!r} is registered twice")
            self._stages[name] = stage
            return stage
        return add

    def __getitem__(self, name: str) -> Stage:
        stages = self._all()
        if name not in stages:
            raise InputError(f"unknown {self.option} {name!r}; known: {', '.join(sorted(stages))}")
        return stages[name]

    def __contains__(self, name: str) -> bool:
        return name in self._all()

    def names(self) -> list[str]:
        """The registered names (the plugins' included), sorted."""
        return sorted(self._all())
