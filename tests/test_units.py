"""Units: datasheet strings to SI with a dimension check; nothing evaluated."""

from __future__ import annotations

import math

import pytest

from emdyn.spec import units as U


@pytest.mark.parametrize("text, dim, si", [
    ("15.09 mH", U.INDUCTANCE, 0.01509),
    ("1.2e-2 N*m/krpm", U.ROT_DAMPING, 1.2e-2 / (1000 * 2 * math.pi / 60)),
    ("400 mm", U.LENGTH, 0.4),
    ("90 deg", U.ANGLE, math.pi / 2),
    ("0.468 V/(rad/s)", U.BACK_EMF, 0.468),
    ("0.402 N*m/A", U.TORQUE_CONSTANT, 0.402),
    ("500 N*mm", U.TORQUE, 0.5),
    ("7.1e-5 kg*m^2", U.INERTIA, 7.1e-5),
    ("3000 rpm", U.ANGULAR_VELOCITY, 100 * math.pi),
    ("2 kHz", U.FREQUENCY, 2000.0),
    ("-12", U.VOLTAGE, -12.0),
    (0.25, U.LENGTH, 0.25),
    (3, U.MASS, 3.0),
])
def test_conversions(text, dim, si):
    assert U.to_si(text, dim) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize("text, fragment", [
    ("2 m", "has dimension [length]; expected mass in kg"),
    ("2 foo", "unknown unit 'foo'"),
    ("kg", "is not '<number> <unit>'"),
    ("__import__('os')", "is not '<number> <unit>'"),
    ("1 __class__", "is not '<number> <unit>'"),
    ("1 m__x", "is not a unit"),
    ("1 kg; rm", "is not '<number> <unit>'"),
    (True, "got a boolean"),
    ([1], "got list"),
])
def test_rejections(text, fragment):
    with pytest.raises(U.UnitError) as info:
        U.to_si(text, U.MASS)
    assert fragment in str(info.value)
