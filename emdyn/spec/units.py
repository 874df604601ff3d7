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
        return _finite(value, value)
    if not isinstance(value, str):
        raise UnitError(f"expected {_a(dim.name)} (number or '<number> <unit>'), got {type(value).__name__}")
    m = _QUANTITY_RE.match(value)
    if m is None:
        raise UnitError(f"'{value}' is not '<number> <unit>' (e.g. '15.09 mH')")
    number = _finite(float(m.group("num")), value)
    unit_text = (m.group("unit") or "").strip()
    if not unit_text:
        return number
    if "__" in unit_text:
        raise UnitError(f"'{unit_text}' is not a unit")
    unit_text = unit_text.replace(_GREEK_MU, _MICRO_SIGN)
    ureg = registry()
    unit = _parse_unit(ureg, unit_text)
    target = ureg.parse_units(dim.si)
    try:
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
            return _finite(quantity.to_root_units().magnitude / (2 * math.pi), value)
        _check_angles(value, quantity, target, dim)
        return _finite(quantity.to(target).magnitude, value)
    except ZeroDivisionError:  # a unit with a zero factor in a denominator: 'V/0', 'm/m/0'
        raise UnitError(f"'{value}' divides by zero") from None
    except OverflowError:  # a power or a conversion beyond the doubles: '1e300 mm^-2'
        raise UnitError(f"'{value}' is beyond the range of numbers") from None


def _finite(value, given) -> float:
    """``value`` as a finite float, or a UnitError naming ``given`` (an integer of 400
    digits, 1e400, .nan or 1e308 km are no quantity of a mechanism)."""
    try:
        x = float(value)
    except OverflowError:
        raise UnitError(f"{str(given)[:40]}{'...' if len(str(given)) > 40 else ''} is beyond the range of "
                        "numbers") from None
    if not math.isfinite(x):
        raise UnitError(f"{given!r} is not a finite number" if isinstance(given, float) else
                        f"'{given}' is not a finite number")
    return x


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


#: A unit's grammar, read here rather than by pint (whose parser evaluates the text's numbers
#: with Python integers, so that '1^400^400^400' would not finish)::
#:
#:     unit     := factor (('*' | '/' | '.' | ' ') factor)*
#:     factor   := (NAME | '(' unit ')') (('^' | '**') EXPONENT)?
#:
#: with EXPONENT a signed number of at most MAX_EXPONENT, and at most MAX_UNIT_LENGTH
#: characters and MAX_UNIT_DEPTH nested parentheses in all.
MAX_UNIT_LENGTH = 100
MAX_EXPONENT = 12
MAX_UNIT_DEPTH = 8
_UNIT_TOKENS = re.compile(r"\s*(?:(?P<name>[A-Za-zµμΩ°][A-Za-z0-9_µμΩ°]*)"
                          r"|(?P<power>\*\*|\^)\s*(?P<exp>\(\s*[-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?\s*\)"
                          r"|[-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?)|(?P<op>[*/.()])|(?P<other>\S))")


def _parse_unit(ureg, unit_text: str):
    """The pint unit of ``unit_text`` (see the grammar above), or a UnitError naming what
    is wrong with it (and, for an unknown name, the nearest common unit)."""
    if len(unit_text) > MAX_UNIT_LENGTH:
        raise UnitError(f"the unit '{unit_text[:40]}...' is {len(unit_text)} characters long; at most "
                        f"{MAX_UNIT_LENGTH}")
    tokens = []
    for m in _UNIT_TOKENS.finditer(unit_text):
        if m.group("other"):
            raise UnitError(f"malformed unit '{unit_text}' (unexpected '{m.group('other')}')")
        tokens.append(m)
    position = 0

    def peek(kind):
        return position < len(tokens) and tokens[position].group(kind) is not None

    def factor(depth):
        nonlocal position
        if position >= len(tokens):
            raise UnitError(f"malformed unit '{unit_text}' (it ends where a unit name should be)")
        m = tokens[position]
        if m.group("name"):
            position += 1
            base = _unit_name(ureg, m.group("name"), unit_text)
        elif m.group("op") == "(":
            if depth >= MAX_UNIT_DEPTH:
                raise UnitError(f"malformed unit '{unit_text}' (parentheses nested too deeply)")
            position += 1
            base = product(depth + 1)
            if not (position < len(tokens) and tokens[position].group("op") == ")"):
                raise UnitError(f"malformed unit '{unit_text}' (a '(' is not closed)")
            position += 1
        else:
            raise UnitError(f"malformed unit '{unit_text}' (expected a unit name, got "
                            f"'{m.group(0).strip()}')")
        if peek("power"):
            exponent = float(tokens[position].group("exp").strip("() "))
            position += 1
            if not abs(exponent) <= MAX_EXPONENT:
                raise UnitError(f"the unit '{unit_text}' has the power {exponent:g}; at most {MAX_EXPONENT}")
            if peek("power"):
                raise UnitError(f"malformed unit '{unit_text}' (a power of a power: write one exponent)")
            base = base**exponent
        return base

    def product(depth):
        nonlocal position
        value = factor(depth)
        while position < len(tokens) and tokens[position].group("op") != ")":
            op = tokens[position].group("op")
            if op in ("*", "/", "."):
                position += 1
            elif not tokens[position].group("name") and op != "(":
                raise UnitError(f"malformed unit '{unit_text}' (unexpected '{tokens[position].group(0).strip()}')")
            value = value / factor(depth) if op == "/" else value * factor(depth)
        return value

    unit = product(0)
    if position != len(tokens):  # a ')' without its '('
        raise UnitError(f"malformed unit '{unit_text}' (a ')' without its '(')")
    return unit


def _unit_name(ureg, name: str, unit_text: str):
    """The pint unit of one name (no arithmetic reaches pint), or a UnitError with the
    nearest common unit."""
    try:
        return ureg.Unit(name)
    except (pint.errors.UndefinedUnitError, ValueError, AttributeError, TypeError):
        near = [u for u in _COMMON_UNITS if u.lower() == name.lower()][:1] or \
            difflib.get_close_matches(name, _COMMON_UNITS, n=1, cutoff=0.6)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        where = f" in '{unit_text}'" if name != unit_text else ""
        raise UnitError(f"unknown unit '{name}'{where}{hint}") from None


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
