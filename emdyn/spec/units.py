"""Quantities with units in specs, converted to SI with a dimension check.

A spec value may be a plain number (taken as SI, seed and datasheet values in SI are
written as-is) or a string ``"<number> <unit>"`` such as ``"15.09 mH"``,
``"1.2e-2 N*m/krpm"``, ``"400 mm"`` or ``"90 deg"``. Units are parsed by pint; before
pint sees a string it must match a strict character whitelist, so no user text reaches
anything that could evaluate it.

Angles are SI-dimensionless (radians), so ``N*m/krpm`` converts to N*m*s (per rad/s):
a datasheet's 1.2e-2 N*m/krpm is 1.1459e-4 N*m*s.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
import tokenize
from dataclasses import dataclass

import pint

#: Number first, then an optional unit made of names, powers, products and quotients.
_QUANTITY_RE = re.compile(
    r"^\s*(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*"
    r"(?P<unit>[A-Za-zµμΩ°][A-Za-z0-9_µμΩ°*/^().\s-]*)?\s*$"
)
#: The Greek mu (U+03BC), which keyboards give as often as the micro sign (U+00B5) pint knows.
_GREEK_MU, _MICRO_SIGN = "\u03bc", "\u00b5"
#: Units the unknown-unit message may suggest: what specs and datasheets write.
_COMMON_UNITS = ("m", "mm", "cm", "um", "km", "kg", "g", "s", "ms", "us", "min", "h", "rad", "deg", "degree",
                 "rpm", "krpm", "rad/s", "Hz", "kHz", "V", "mV", "kV", "A", "mA", "ohm", "kohm", "mohm", "H", "mH",
                 "uH", "N", "N*m", "mN*m", "N*mm", "W", "kW", "J", "kg*m^2", "g*cm^2", "kg*cm^2", "percent")


@dataclass(frozen=True)
class Dimension:
    """An expected physical dimension and the SI unit values are converted to.

    Attributes
    ----------
    name : str
        Human name used in error messages ("inductance").
    si : str
        pint unit string of the SI target ("H").
    """

    name: str
    si: str


# The dimensions specs use. Angles and ratios are dimensionless.
LENGTH = Dimension("length", "m")
MASS = Dimension("mass", "kg")
TIME = Dimension("time", "s")
INERTIA = Dimension("moment of inertia", "kg*m^2")
ANGLE = Dimension("angle", "rad")
DIMENSIONLESS = Dimension("dimensionless ratio", "dimensionless")
ANGULAR_VELOCITY = Dimension("angular velocity", "rad/s")
VELOCITY = Dimension("velocity", "m/s")
ACCELERATION = Dimension("acceleration", "m/s^2")
FREQUENCY = Dimension("frequency", "Hz")
#: A gear on a prismatic joint: motor radians per metre of travel (a screw of lead 10 mm
#: per turn: 2 pi / 0.01 m = 628 rad/m).
LINEAR_GEAR = Dimension("linear gear ratio", "rad/m")
VOLTAGE = Dimension("voltage", "V")
CURRENT = Dimension("current", "A")
RESISTANCE = Dimension("resistance", "ohm")
INDUCTANCE = Dimension("inductance", "H")
TORQUE = Dimension("torque", "N*m")
FORCE = Dimension("force", "N")
BACK_EMF = Dimension("back-EMF constant", "V*s/rad")
TORQUE_CONSTANT = Dimension("torque constant", "N*m/A")
ROT_DAMPING = Dimension("rotational damping", "N*m*s/rad")
LIN_DAMPING = Dimension("linear damping", "N*s/m")
ROT_STIFFNESS = Dimension("rotational stiffness", "N*m/rad")
LIN_STIFFNESS = Dimension("linear stiffness", "N/m")
DENSITY_LINEAR = Dimension("mass per length", "kg/m")
BENDING_STIFFNESS = Dimension("bending stiffness", "N*m^2")


def dimension_of(si: str) -> Dimension:
    """The dimension of this module whose SI unit is ``si`` ("rad": angle), for a value
    known only by its unit (a parameter, an output); "1" or "" is a ratio."""
    if si in ("1", ""):
        return DIMENSIONLESS
    for dim in globals().values():
        if isinstance(dim, Dimension) and dim.si == si:
            return dim
    return Dimension("quantity", si)


class UnitError(ValueError):
    """A value's unit is unknown, malformed or of the wrong dimension."""


@functools.lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The one pint registry emdyn uses, built on first use.

    ``krpm`` (datasheets' viscous damping is per krpm) is added to pint's defaults.
    """
    ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
    ureg.define("krpm = 1000 * revolutions_per_minute")
    return ureg


def to_si(value, dim: Dimension) -> float:
    """Convert a spec value to a float in the SI unit of ``dim``.

    Parameters
    ----------
    value : int, float or str
        A plain number (already SI) or ``"<number> <unit>"``.
    dim : Dimension
        The dimension the field must have.

    Returns
    -------
    float
        The value in ``dim.si``.

    Raises
    ------
    UnitError
        Malformed text, unknown unit, or a unit of another dimension.
    """
    if isinstance(value, bool):
        raise UnitError(f"expected {_a(dim.name)} (number or '<number> <unit>'), got a boolean")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise UnitError(f"expected {_a(dim.name)} (number or '<number> <unit>'), got {type(value).__name__}")
    m = _QUANTITY_RE.match(value)
    if m is None:
        raise UnitError(f"'{value}' is not '<number> <unit>' (e.g. '15.09 mH')")
    number = float(m.group("num"))
    unit_text = (m.group("unit") or "").strip()
    if not unit_text:
        return number
    if "__" in unit_text:
        raise UnitError(f"'{unit_text}' is not a unit")
    unit_text = unit_text.replace(_GREEK_MU, _MICRO_SIGN)
    ureg = registry()
    unit = _parse_unit(ureg, unit_text)
    target = ureg.parse_units(dim.si)
    quantity = number * unit
    if quantity.dimensionality != target.dimensionality:
        hint = " ('Nm' is not newton metres to pint: write N*m)" if "Nm" in unit_text else ""
        raise UnitError(
            f"'{value}' has dimension {quantity.dimensionality}; expected {dim.name} "
            f"in {dim.si} or a compatible unit{hint}"
        )
    if dim is FREQUENCY and _radian_power(quantity) == 1:
        # an angle per time (30 rpm, 1 cycle/s, pi rad/s) as a frequency: cycles per second,
        # one cycle being 2 pi rad (pint, counting angles as dimensionless, would give 2 pi Hz)
        return float(quantity.to_root_units().magnitude / (2 * math.pi))
    _check_angles(value, quantity, target, dim)
    return float(quantity.to(target).magnitude)


def unit_text(text: str) -> str | None:
    """The unit part of ``"<number> <unit>"`` ("" for a plain number), None for other text."""
    m = _QUANTITY_RE.match(text)
    return None if m is None else (m.group("unit") or "").strip()


def is_quantity_text(text: str, dim: Dimension | None = None) -> bool:
    """Whether ``text`` is ``"<number> <unit>"`` with a unit pint knows (of the dimension of
    ``dim`` if given), or a plain number: an input written so is a constant, anything else
    an expression."""
    unit = unit_text(text)
    if unit is None or "__" in unit:
        return False
    if not unit:
        return True
    ureg = registry()
    try:
        parsed = _parse_unit(ureg, unit.replace(_GREEK_MU, _MICRO_SIGN))
    except UnitError:
        return False
    return dim is None or parsed.dimensionality == ureg.parse_units(dim.si).dimensionality


def _parse_unit(ureg, unit_text: str):
    """The pint unit of ``unit_text``, or a UnitError naming what is wrong with it (and,
    for an unknown name, the nearest common unit)."""
    try:
        return ureg.parse_units(unit_text)
    except pint.errors.UndefinedUnitError as exc:
        given = exc.unit_names if isinstance(exc.unit_names, (list, tuple)) else [exc.unit_names]
        name = str(given[0]) if given else unit_text
        near = [u for u in _COMMON_UNITS if u.lower() == name.lower()][:1] or \
            difflib.get_close_matches(name, _COMMON_UNITS, n=1, cutoff=0.6)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        where = f" in '{unit_text}'" if name != unit_text else ""
        raise UnitError(f"unknown unit '{name}'{where}{hint}") from None
    # pint's parser is Python's tokenizer and a recursive evaluator: a missing ')' raises
    # tokenize.TokenError, 'm^0' a KeyError, thousands of factors a RecursionError
    except (pint.errors.PintError, AssertionError, ValueError, TypeError, AttributeError, SyntaxError, KeyError,
            IndexError, RecursionError, tokenize.TokenError) as exc:
        raise UnitError(f"malformed unit '{unit_text}' ({exc.__class__.__name__})") from None


def _radian_power(quantity) -> float:
    """The power of the radian in ``quantity``'s root units (pint counts angles as
    dimensionless, so only this tells 30 rpm from 30 1/min)."""
    return dict(quantity.to_root_units().unit_items()).get("radian", 0)


def _check_angles(value, quantity, target, dim: Dimension) -> None:
    """Angles are dimensionless to pint, which takes 10 deg^2 as an angle and 1 Hz as
    1 rad/s: refuse a value whose angle power is not the field's (a value without angles
    is taken as SI: 1/s for rad/s), and hertz (cycles) where radians count."""
    have, want = _radian_power(quantity), _radian_power(1.0 * target)
    if have not in (0, want):
        raise UnitError(f"'{value}' has angle^{have:g} in it; expected {dim.name} in {dim.si}")
    if have == 0 and want != 0 and any(name.endswith("hertz") for name, _ in quantity.unit_items()):
        raise UnitError(f"'{value}': Hz counts cycles, and {dim.name} is in {dim.si}: write the unit with rad "
                        f"(1 Hz is 2 pi rad/s)")


def _a(noun: str) -> str:
    """``noun`` with its indefinite article: "an angle", "a length"."""
    return f"{'an' if noun[:1].lower() in 'aeiou' else 'a'} {noun}"


def joint_position_text(value: float, joint_type: str) -> str:
    """A joint position [rad or m] for a message: degrees for a revolute joint (as specs
    are usually written), metres otherwise; six significant digits."""
    if joint_type == "revolute":
        return f"{math.degrees(value):.6g} deg"
    return f"{value:.6g} m"
