"""The E_pen term of a character for a ``PenConfig``: built once, served by a worker process where configured.

Terms are built once per character (weakly keyed: they go with it), formulation and sample counts. With
``PenConfig.worker`` and where forking is safe (``refm_opt.processes``), the term is served by a
``TermWorker``; at most ``WORKERS_RUNNING`` such child processes stay alive, the least recently used
beyond that stopping (a stopped worker restarts at its next request).
"""

from __future__ import annotations

import weakref

from refm_opt.energy.config import PenConfig
from refm_opt.energy.pen_protocol import PenTerm
from refm_opt.energy.sphere_term import SpherePenetrationTerm
from refm_opt.energy.term_worker import TermWorker, worker_for
from refm_opt.energy.vertex_term import VertexPenetrationTerm
from refm_opt.mapping.rig_mapping import RigMapping
from refm_opt.skeleton import Character

WORKERS_RUNNING = 4  # E_pen child processes kept alive
_TERMS: "weakref.WeakKeyDictionary[Character, dict]" = weakref.WeakKeyDictionary()
_RECENT_WORKERS: list = []  # weak references, most recently used first


def pen_term_for(character: Character, mapping: RigMapping, config: PenConfig = PenConfig()) -> PenTerm:
    """The E_pen term of ``character`` (with its ``mapping``) as ``config`` says (module notes)."""
    terms = _TERMS.setdefault(character, {})
    key = (config.formulation, config.samples if config.formulation == "vertices" else None)
    if key not in terms:
        if config.formulation == "vertices":
            terms[key] = VertexPenetrationTerm(character, mapping, n_query=config.samples[0],
                                               n_reference=config.samples[1])
        else:
            terms[key] = SpherePenetrationTerm(character, mapping)
    if not config.worker:
        return terms[key]
    if (key, "worker") not in terms:
        terms[(key, "worker")] = worker_for(terms[key]) or terms[key]
    served = terms[(key, "worker")]
    if isinstance(served, TermWorker):
        keep_running(served)
    return served


def keep_running(worker: TermWorker) -> None:
    """Mark ``worker`` as the most recently used; stop the least recently used beyond ``WORKERS_RUNNING``."""
    alive = [w for w in (r() for r in _RECENT_WORKERS) if w is not None and w is not worker]
    for old in alive[WORKERS_RUNNING - 1:]:
        old.close()
    _RECENT_WORKERS[:] = [weakref.ref(w) for w in [worker] + alive[:WORKERS_RUNNING - 1]]
