"""Named physical parameters of a model: the vector ``p`` of the generated code.

Every physical number a model uses (masses, lengths, motor constants, gear ratios, driver
gains) is a named entry of ``p`` rather than a constant baked into the C, so a sweep, an
identification or an optimization changes numbers without recompiling. Names follow the
spec's field paths, e.g. ``motors.m1.gear`` or ``bodies.link2.com.x``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class Parameter:
    """One entry of ``p``: name, nominal SI value and unit text."""

    name: str
    value: float
    unit: str


class ParameterBuilder:
    """Collects parameters while a model is built; hands out their CasADi symbols."""

    def __init__(self):
        self._entries: list[Parameter] = []
        self._symbols: list = []
        self._index: dict[str, int] = {}

    def add(self, name: str, value: float, unit: str):
        """Declare a parameter and return its SX symbol (the same symbol if declared twice)."""
        if name in self._index:
            return self._symbols[self._index[name]]
        self._index[name] = len(self._entries)
        self._entries.append(Parameter(name, float(value), unit))
        sym = ca.SX.sym(name)
        self._symbols.append(sym)
        return sym

    def vec3(self, name: str, values, unit: str):
        """Three parameters ``name.x|y|z`` as a 3x1 SX column."""
        return ca.vertcat(*[self.add(f"{name}.{c}", v, unit) for c, v in zip("xyz", values)])

    def freeze(self) -> tuple["ParameterTable", ca.SX]:
        return ParameterTable(tuple(self._entries)), (ca.vertcat(*self._symbols) if self._symbols else ca.SX(0, 1))


@dataclass(frozen=True)
class ParameterTable:
    """The ordered parameters of a built model."""

    entries: tuple

    @property
    def names(self) -> tuple:
        return tuple(p.name for p in self.entries)

    @property
    def values(self) -> np.ndarray:
        return np.array([p.value for p in self.entries], dtype=float)

    def __len__(self) -> int:
        return len(self.entries)

    def index(self, name: str) -> int:
        """Position of ``name`` in ``p``; a short name (``m1.gear``) is accepted when it
        is the unique suffix of one full name (``motors.m1.gear``)."""
        names = self.names
        if name in names:
            return names.index(name)
        matches = [i for i, n in enumerate(names) if n.endswith("." + name)]
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            raise KeyError(f"parameter '{name}' is ambiguous: {[names[i] for i in matches]}")
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
        hint = f"; did you mean {close}?" if close else ""
        raise KeyError(f"unknown parameter '{name}'{hint} ({len(names)} parameters; see `emdyn check`)")

    def vector(self, overrides=None) -> np.ndarray:
        """The nominal ``p`` with ``overrides`` ({name: SI value}) applied."""
        p = self.values
        for name, value in (overrides or {}).items():
            p[self.index(name)] = float(value)
        return p
