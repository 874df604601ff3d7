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


#: The value checks of a parameter and what a failing override is told. The first three
#: are the spec loader's checks of the field; a structural zero (a motor's La: with La = 0
#: the current is an algebraic variable of the compiled model) must keep its zero-ness.
BOUNDS = {
    "": None,
    "positive": "must be > 0, as in the spec",
    "nonnegative": "must be >= 0, as in the spec",
    "nonzero": "must be non-zero, as in the spec",
    "kept_positive": "must stay > 0: the model was built with a nonzero value (a state that a zero "
                     "would make algebraic); give 0 in the spec instead",
    "kept_zero": "must stay 0: the model was built with 0 (an algebraic variable); give the value in the "
                 "spec instead",
}


@dataclass(frozen=True)
class Parameter:
    """One entry of ``p``: name, nominal SI value, unit text and the check its spec field
    has (a key of :data:`BOUNDS`; overrides must pass it too)."""

    name: str
    value: float
    unit: str
    bound: str = ""

    def violation(self, value: float) -> str | None:
        """Why ``value`` [SI] is not valid for this parameter, or None."""
        if not np.isfinite(value):
            return "must be finite"
        b = self.bound
        if ((b in ("positive", "kept_positive") and not value > 0) or (b == "nonnegative" and value < 0)
                or (b == "nonzero" and value == 0) or (b == "kept_zero" and value != 0)):
            return BOUNDS[b]
        return None


class ParameterBuilder:
    """Collects parameters while a model is built; hands out their CasADi symbols."""

    def __init__(self):
        self._entries: list[Parameter] = []
        self._symbols: list = []
        self._index: dict[str, int] = {}

    def add(self, name: str, value: float, unit: str, bound: str = ""):
        """Declare a parameter and return its SX symbol (the same symbol if declared twice).
        ``bound``: the value check of its spec field (see :data:`BOUNDS`)."""
        if bound not in BOUNDS:
            raise ValueError(f"unknown parameter bound '{bound}'; valid: {sorted(BOUNDS)}")
        if name in self._index:
            return self._symbols[self._index[name]]
        self._index[name] = len(self._entries)
        self._entries.append(Parameter(name, float(value), unit, bound))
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
        close = [f"'{c}'" for c in difflib.get_close_matches(name, names, n=3, cutoff=0.5)]
        hint = f"; did you mean {' or '.join(close) if len(close) < 3 else ', '.join(close[:-1]) + ' or ' + close[-1]}?" \
            if close else ""
        raise KeyError(f"unknown parameter '{name}'{hint} ({len(names)} parameters; see `emdyn check`)")

    def check(self, index: int, value: float) -> float:
        """``value`` [SI] for parameter ``index``, or ValueError saying which check of its
        spec field it fails (a gear of 0, a negative mass...)."""
        entry = self.entries[index]
        why = entry.violation(value)
        if why is not None:
            unit = "" if entry.unit in ("", "1") else f" {entry.unit}"
            raise ValueError(f"parameter '{entry.name}' = {value!r}{unit}: {why}")
        return value

    def vector(self, overrides=None) -> np.ndarray:
        """The nominal ``p`` with ``overrides`` ({name: SI value}) applied, each checked
        as the spec loader checks its field."""
        p = self.values
        for name, value in (overrides or {}).items():
            i = self.index(name)
            p[i] = self.check(i, float(value))
        return p
