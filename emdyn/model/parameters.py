"""Named physical parameters of a model: the vector ``p`` of the generated code.

Every physical number a model uses (masses, lengths, motor constants, gear ratios, driver
gains) is a named entry of ``p`` rather than a constant baked into the C, so a sweep, an
identification or an optimization changes numbers without recompiling. Names follow the
spec's field paths, e.g. ``motors.m1.gear`` or ``bodies.link2.com.x``.
"""

from __future__ import annotations

import difflib
import functools
import re
from collections.abc import Mapping
from dataclasses import dataclass
from numbers import Real

import casadi as ca
import numpy as np

#: The value checks of a parameter and what a failing override is told. ``positive``,
#: ``nonnegative`` and ``nonzero`` are the spec loader's checks of the field; a structural
#: zero (a motor's La: with La = 0 the current is an algebraic variable of the compiled
#: model) must keep its zero-ness (``kept_positive``, ``kept_zero``).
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


#: A body's mass and inertia entries, ``bodies.<name>.mass`` and ``...inertia.xx`` etc.:
#: an override of any of them is checked with the whole tensor (a rigid body's, as the spec's).
_BODY_ENTRY = re.compile(r"^(bodies\..+)\.(mass|inertia\.(?:xx|yy|zz|xy|xz|yz))$")  # names may hold '.
_INERTIA_KEYS = {"xx": (0, 0), "yy": (1, 1), "zz": (2, 2), "xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


@dataclass(frozen=True)
class Parameter:
    """One entry of ``p``: name, nominal SI value, unit text and the check its spec field
    has (a key of :data:`BOUNDS`; overrides must pass it too). ``per_mass``: the mass
    parameter this value is proportional to (a shape's inertia), "" if none."""

    name: str
    value: float
    unit: str
    bound: str = ""
    per_mass: str = ""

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

    def add(self, name: str, value: float, unit: str, bound: str = "", per_mass: str = ""):
        """Declare a parameter and return its SX symbol (the same symbol if declared twice).
        ``bound``: the value check of its spec field (see :data:`BOUNDS`); ``per_mass``: a
        mass parameter the value scales with when only that mass is overridden."""
        if bound not in BOUNDS:
            raise ValueError(f"unknown parameter bound '{bound}'; valid: {sorted(BOUNDS)}")
        if name in self._index:
            return self._symbols[self._index[name]]
        self._index[name] = len(self._entries)
        self._entries.append(Parameter(name, float(value), unit, bound, per_mass))
        sym = ca.SX.sym(name)
        self._symbols.append(sym)
        return sym

    def vec3(self, name: str, values, unit: str):
        """Three parameters ``name.x|y|z`` as a 3x1 SX column."""
        return ca.vertcat(*[self.add(f"{name}.{c}", v, unit) for c, v in zip("xyz", values)])

    def freeze(self) -> tuple[ParameterTable, ca.SX]:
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
        listed = " or ".join(close) if len(close) < 3 else ", ".join(close[:-1]) + " or " + close[-1]
        hint = f"; did you mean {listed}?" if close else ""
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
        as the spec loader checks its field.

        A body whose inertia came from its shape keeps the shape's: overriding its mass
        alone scales its inertia entries with it (a uniform rod of twice the mass has
        twice the inertia). The mass and inertia of a body with any of them overridden
        are then checked together, as the spec's are (a positive semidefinite tensor
        within the triangle inequality; zero inertia for zero mass).
        """
        p = self.values
        if not overrides:
            return p
        if not isinstance(overrides, Mapping):
            raise TypeError(f"parameter overrides are a mapping {{name: SI value}}, got {type(overrides).__name__}")
        touched = {}
        for name, value in overrides.items():
            if not isinstance(name, str):
                raise TypeError(f"a parameter is named by text ('motors.m1.gear' or 'm1.gear'), got {name!r}")
            i = self.index(name)
            if i in touched:  # two names of one parameter: which one was meant is not ours to guess
                raise ValueError(f"parameter '{self.names[i]}' is given twice, as '{touched[i]}' and as '{name}'")
            p[i] = self.check(i, _number(name, value))
            touched[i] = name
        for m in touched:
            nominal = self.entries[m].value
            for i in self._scaled_by.get(m, ()):
                if i not in touched and nominal != 0:
                    p[i] = self.entries[i].value * p[m] / nominal
        names = self.names
        for body in sorted({match.group(1) for match in (_BODY_ENTRY.match(names[i]) for i in touched) if match}):
            self._check_body(body, p)
        return p

    @functools.cached_property
    def _scaled_by(self) -> dict:
        """{index of a mass: indices of the entries proportional to it} (``per_mass``)."""
        names = self.names
        out: dict = {}
        for i, entry in enumerate(self.entries):
            if entry.per_mass:
                out.setdefault(names.index(entry.per_mass), []).append(i)
        return out

    def _check_body(self, body: str, p: np.ndarray) -> None:
        """ValueError if the mass and inertia of ``body`` (``bodies.<name>``) in ``p`` are
        no rigid body's (the spec loader's check, emdyn.spec.validate.inertia_problem)."""
        from emdyn.spec.validate import inertia_problem  # the spec stage's check, used as is

        names = self.names
        if f"{body}.mass" not in names or f"{body}.inertia.xx" not in names:
            return
        inertia = np.zeros((3, 3))
        for key, (a, b) in _INERTIA_KEYS.items():
            inertia[a, b] = inertia[b, a] = p[names.index(f"{body}.inertia.{key}")]
        problem = inertia_problem(p[names.index(f"{body}.mass")], inertia)
        if problem is not None:
            raise ValueError(f"parameters of '{body}' after the overrides: {problem}")


def _number(name: str, value) -> float:
    """An override's value as a float, or the TypeError / ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        raise TypeError(f"parameter '{name}' must be a number [SI], got {type(value).__name__}")
    try:
        return float(value)
    except OverflowError:  # an int beyond any double
        raise ValueError(f"parameter '{name}' = {value!r} is beyond the range of numbers") from None
