"""Energy configuration: the report's weights as defaults, loadable from TOML."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

from refm_opt.errors import InputError
from refm_opt.io.toml_file import read_toml


@dataclass(frozen=True)
class EnergyConfig:
    """Weights of ``E = w_sem E_sem + w_init E_init + w_pen E_pen + w_smo E_smo + w_curv E_curv``.

    ``dt`` is the time step of ``E_curv``'s acceleration (the report: 1/60 s);
    ``eps`` (m^2/s^4) keeps the acceleration norm differentiable at zero. A
    weight of 0 switches a term off (E_sem is also off when no semantic
    encoder is installed; reports say so).
    """

    sem: float = 0.5
    init: float = 0.1
    pen: float = 2.0
    smo: float = 0.1
    curv: float = 0.1
    dt: float = 1.0 / 60.0
    eps: float = 1e-8

    @classmethod
    def from_toml(cls, path: str | Path) -> "EnergyConfig":
        """Read ``[energy]`` (or top-level keys) of a TOML file; unknown keys are errors naming the file."""
        path = Path(path)
        data = read_toml(path, "config")
        data = data.get("energy", data)
        known = {f.name for f in fields(cls)}
        for key, value in data.items():
            if key not in known:
                raise InputError(f"unknown energy key {key!r}; known: {sorted(known)}", path, f"key {key!r}")
            if not isinstance(value, (int, float)) or value < 0:
                raise InputError(f"{key} must be a non-negative number, got {value!r}", path, f"key {key!r}")
        return cls(**{k: float(v) for k, v in data.items()})
