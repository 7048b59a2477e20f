"""Method names: ``init[+refine][@mask][:free][/align]`` -> ``RetargetOptions``.

One name says what ``refm retarget`` would be told by flags: ``copy``,
``ik+direct`` (``--init ik --refine direct``), ``copy+direct@all``
(``--mask all``), ``ik+direct:free`` (``--contact-hold off``), ``copy/rest``
(``--align rest``). Dataset runs (``evaluation.run_dataset``) and batches
(``refm batch``) name their methods this way.
"""

from __future__ import annotations

from dataclasses import replace

from refm_opt.config import RetargetConfig
from refm_opt.errors import InputError
from refm_opt.pipeline import INITIALISERS, REFINERS, RetargetOptions


def method_options(method: str, frames: str | None = None, fps: float | None = None,
                   config: RetargetConfig | None = None) -> RetargetOptions:
    """``RetargetOptions`` of the method name ``method`` (module notes), on ``config`` (default settings)."""
    name, _, align = method.partition("/")
    name, _, hold = name.partition(":")
    if hold not in ("", "free"):
        raise InputError(f"unknown method suffix :{hold} in {method!r}; known: :free")
    spec, _, mask = name.partition("@")
    init, _, refine = spec.partition("+")
    if init not in INITIALISERS.names() or (refine and refine not in REFINERS.names()):
        raise InputError(f"unknown method {method!r}: inits {', '.join(INITIALISERS.names())}, "
                         f"refinements {', '.join(REFINERS.names())}")
    config = (config or RetargetConfig()).with_overrides(mask=mask or None, contact_hold=False if hold else None)
    options = RetargetOptions(init=init, refine=refine or "none", frames=frames, fps=fps, config=config)
    return replace(options, align=align) if align else options


def method_name(init: str, refine: str | None = None) -> str:
    """The method name (module notes) of an initialisation and a refinement (``None`` or ``"none"``: none),
    as a report gives them; the inverse of ``method_options`` for these two parts."""
    return init if refine in (None, "none") else f"{init}+{refine}"
