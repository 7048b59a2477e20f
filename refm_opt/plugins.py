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
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np

if TYPE_CHECKING:  # for the annotations only: the rig types do not need the plugins
    from refm_opt.rig import RigPair
    from refm_opt.skeleton import Motion

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReportContext:
    """What a report hook sees after a retargeting: the rig pair and the motions (target skeleton)."""

    pair: RigPair
    source_motion: Motion  # the canonicalised source clip (source skeleton)
    init_motion: Motion
    final_motion: Motion
    metrics: str = "all"  # "all", or "fast": the hooks skip what needs the mesh (the Pen metrics)


class SemanticModel(Protocol):
    """A frozen semantic encoder (``learned.semantic.SemanticModel``) as the energy and metrics use it."""

    name: str

    def embed(self, skeleton, mapping, motion) -> np.ndarray:
        """Window embeddings (W, D) of a Motion on its rig."""

    def embedding_function(self, skeleton, mapping, frames: int, fps: float):
        """CasADi Function ``(Q (4J, T), R (3, T)) -> (D, W)`` of the same embeddings."""


@dataclass
class Registry:
    """Commands (name -> (help, configure parser, run)), report hooks (context -> dict to merge),
    ``semantic_model``, a factory of the default semantic encoder (None: E_sem and Sem_sim are off),
    ``versions`` (model or code name -> version, e.g. a digest of the encoder's weights or of a plugin
    package's sources: batch config hashes cover them), ``summaries`` (batch result rows -> markdown
    sections, e.g. means with intervals) and ``refiners`` (refinements beside refm_opt's own,
    ``--refine NAME``: the learned field's)."""

    commands: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = (
        field(default_factory=dict))
    report_hooks: list[Callable[[ReportContext], dict]] = field(default_factory=list)
    semantic_model: Callable[[], SemanticModel] | None = None
    versions: dict[str, str] = field(default_factory=dict)
    summaries: list[Callable[[list[dict]], str]] = field(default_factory=list)
    refiners: dict[str, Callable] = field(default_factory=dict)  # --refine NAME -> (pair, initial, options) -> (motion, report)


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
