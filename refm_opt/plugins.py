"""Extensions found through the ``refm.plugins`` entry-point group.

A plugin is a callable ``register(registry)``. Packages built on refm_opt
(``evaluation``, ``learned``) add CLI commands and report hooks this way, so
that refm_opt runs alone and never imports them.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import entry_points
from typing import Callable

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReportContext:
    """What a report hook sees after a retargeting: the rig pair and the motions (target skeleton)."""

    pair: object  # refm_opt.retarget.copy_init.RigPair
    source_motion: object  # the (canonicalised) source Motion
    init_motion: object
    final_motion: object


@dataclass
class Registry:
    """Commands (name -> (help, configure parser, run)) and report hooks (context -> dict to merge)."""

    commands: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = (
        field(default_factory=dict))
    report_hooks: list[Callable[[ReportContext], dict]] = field(default_factory=list)


@lru_cache(maxsize=1)
def registry() -> Registry:
    """The registry with every installed plugin loaded (once)."""
    reg = Registry()
    for ep in entry_points(group="refm.plugins"):
        try:
            ep.load()(reg)
        except ImportError as exc:  # an optional extra that is not installed
            log.info("plugin %s not loaded: %s", ep.name, exc)
    return reg
