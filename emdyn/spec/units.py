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

import functools
import math
import re
from dataclasses import dataclass

import pint

#: Number first, then an optional unit made of names, powers, products and quotients.
_QUANTITY_RE = re.compile(
    r"^\s*(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*"
    r"(?P<unit>[A-Za-zµΩ°][A-Za-z0-9_µΩ°*/^().\s-]*)?\s*$"
)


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
    ureg = registry()
    try:
        unit = ureg.parse_units(unit_text)
    except (pint.errors.PintError, AssertionError, ValueError, TypeError, AttributeError, SyntaxError) as exc:
        raise UnitError(f"unknown unit '{unit_text}' ({exc.__class__.__name__})") from None
    target = ureg.parse_units(dim.si)
    quantity = number * unit
    if quantity.dimensionality != target.dimensionality:
        raise UnitError(
            f"'{value}' has dimension {quantity.dimensionality}; expected {dim.name} "
            f"in {dim.si} or a compatible unit"
        )
    return float(quantity.to(target).magnitude)


def _a(noun: str) -> str:
    """``noun`` with its indefinite article: "an angle", "a length"."""
    return f"{'an' if noun[:1].lower() in 'aeiou' else 'a'} {noun}"


def joint_position_text(value: float, joint_type: str) -> str:
    """A joint position [rad or m] for a message: degrees for a revolute joint (as specs
    are usually written), metres otherwise; six significant digits."""
    if joint_type == "revolute":
        return f"{math.degrees(value):.6g} deg"
    return f"{value:.6g} m"
