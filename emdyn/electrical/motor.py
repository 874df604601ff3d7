"""DC motor, gear and driver: circuit rows and joint-side generalized force.

The motor's contribution to the DAE (seed Eq. 13-15 and 17-20, Fig. 2, Eq. 23-24), for a
motor on joint k with gear ratio N, motor speed ``w = N q'_k``::

    circuit:      La I' + Ra I + Ka w - V_t = 0                         (Eq. 13-14, 18)
    joint force:  N (Kb I - b w - tau_c tanh(w / w_s)) - N^2 J_r q''_k  (Eq. 15, 19)

The current ``I`` is a differential state; the seed's armature charge (``I = qbar'``) is
not carried because nothing depends on it, so it can never enter the error test.

Outputs: ``<motor>.torque`` is the generated (electromagnetic) torque referred to the
joint, ``N Kb I`` -- the seed's "generated torque" (Fig. 3, 6), in ideal mode exactly
the requested torque; ``<motor>.shaft_torque`` is what reaches the joint after friction
and the rotor's inertia.

Sign convention: a positive current produces a positive motor torque, which drives the
joint's coordinate positive for positive N.

Drivers (:func:`driver_output`):

- ``voltage``: ``V_t = V_in``.
- ``current_feedback`` (Fig. 2): the amplifier output ``u = sat(A (V_in - R1 I))``,
  limited smoothly to +-V_bus, drives R1 and the armature in series, so
  ``V_t = u - R1 I``. Statically, without saturation, this is Eq. 23 with
  ``R_m = Ra`` (stall): ``I = A V_in / (Ra + (1 + A) R1)`` -> ``V_in / R1`` as A -> inf
  (Eq. 24).

Ideal-torque mode (the seed's "user-specified torque"): the motor, its rotor and its
friction are replaced by the torque its command asks for, ``N Kb I_cmd`` with
``I_cmd = V_in / R1`` (current feedback, Eq. 24) or ``V_in / Ra`` (voltage driver: the
stall current). Its outputs then report ``I_cmd`` and the quasi-static terminal voltage
``Ra I_cmd + Ka w`` that torque would need, so the two modes can be compared signal by
signal and a required voltage above the bus is visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from emdyn.spec.schema import MOTOR_FIELD_CHECKS


@dataclass(frozen=True)
class MotorSymbols:
    """Parameter symbols of one motor and its driver."""

    Ka: object
    Kb: object
    Ra: object
    La: object
    J: object
    b: object
    tau_c: object
    w_s: object
    N: object
    V_bus: object
    I_peak: object
    A: object = None
    R1: object = None
    width: object = None


def declare_motor_parameters(motor, params, *, linear: bool) -> MotorSymbols:
    """Declare ``motors.<name>.<field>`` parameters (and ``.driver.<field>``); ``linear``:
    the motor drives a prismatic joint, its gear in rad/m."""
    pre = f"motors.{motor.name}"
    # each with the check its spec field has, for overrides
    add = lambda f, unit: params.add(f"{pre}.{f}", getattr(motor, f), unit, MOTOR_FIELD_CHECKS[f])
    s = {
        "Ka": add("Ka", "V*s/rad"), "Kb": add("Kb", "N*m/A"), "Ra": add("Ra", "ohm"),
        # La = 0 makes the current algebraic in the compiled model (emdyn.model.states): keep its zero-ness
        "La": params.add(f"{pre}.La", motor.La, "H", "kept_positive" if motor.La > 0 else "kept_zero"),
        "J": add("rotor_inertia", "kg*m^2"), "b": add("damping", "N*m*s/rad"),
        "tau_c": add("static_friction", "N*m"), "w_s": add("friction_smoothing", "rad/s"),
        "N": add("gear", "rad/m" if linear else "1"), "V_bus": add("bus_voltage", "V"), "I_peak": add("peak_current",
                                                                                                      "A"),
    }
    d = motor.driver
    if d.type == "current_feedback":
        s.update(A=params.add(f"{pre}.driver.gain", d.gain, "1", "positive"),
                 R1=params.add(f"{pre}.driver.sense_resistance", d.sense_resistance, "ohm", "positive"),
                 width=params.add(f"{pre}.driver.saturation_width", d.saturation_width, "V", "positive"))
    return MotorSymbols(**s)


def softplus(x, width):
    """``width * log(1 + exp(x / width))`` without overflow; smooth max(x, 0)."""
    return ca.fmax(x, 0) + width * ca.log1p(ca.exp(-ca.fabs(x) / width))


def smooth_saturation(x, limit, width):
    """Clamp ``x`` to [-limit, limit] with smooth corners of width ``width`` [V].

    Within a few widths of the interior it equals ``x`` to ~exp(-distance/width), unlike
    ``limit*tanh(x/limit)`` which bends everywhere (7.6 % low at half the limit).
    """
    return x - softplus(x - limit, width) + softplus(-x - limit, width)


def driver_output(motor, s: MotorSymbols, vin, current):
    """Amplifier output and motor terminal voltage [V] for the motor's driver."""
    if motor.driver.type == "voltage":
        return vin, vin
    u = smooth_saturation(s.A * (vin - s.R1 * current), s.V_bus, s.width)
    return u, u - s.R1 * current


def command_current(motor, s: MotorSymbols, vin):
    """The current [A] the command asks for: Eq. 24 (current feedback) or stall current."""
    return vin / (s.R1 if motor.driver.type == "current_feedback" else s.Ra)


def command_gain(motor) -> float:
    """Joint torque [N m] per volt of V_in in ideal operation (numbers of the spec), used
    to turn torque commands into V_in (seed Eq. 15 with Eq. 24)."""
    r = motor.driver.sense_resistance if motor.driver.type == "current_feedback" else motor.Ra
    return motor.gear * motor.Kb / r


@dataclass(frozen=True)
class MotorTerms:
    """What one motor contributes.

    Attributes
    ----------
    joint_force : SX
        Generalized force on the driven joint [N m or N] (0 when the joint is locked):
        the shaft torque, i.e. the generated torque ``N Kb I`` less friction and the
        rotor's inertial reaction ``N^2 J q''``.
    rows : list of SX
        Circuit residual rows (empty in ideal mode).
    outputs : dict of name -> (SX, unit)
    kinetic, magnetic : SX
        Rotor kinetic and inductor energy [J].
    """

    joint_force: object
    rows: list
    outputs: dict
    kinetic: object
    magnetic: object


def motor_terms(motor, s: MotorSymbols, mode: str, qd, qdd, current, current_rate, vin, locked: bool,
                *, force_unit: str) -> MotorTerms:
    """Equations of one motor. ``qd``, ``qdd``: joint rate and acceleration (0 if locked);
    ``force_unit``: of the joint force, "N*m" (revolute) or "N" (prismatic: the gear is
    then in rad/m, and ``torque`` a force)."""
    w = s.N * qd
    name = motor.name
    if mode == "ideal":
        i_cmd = command_current(motor, s, vin)
        torque = s.N * s.Kb * i_cmd
        v_t = s.Ra * i_cmd + s.Ka * w
        outputs = {
            f"{name}.i": (i_cmd, "A"), f"{name}.v": (v_t, "V"), f"{name}.vin": (vin, "V"),
            f"{name}.torque": (torque, force_unit), f"{name}.shaft_torque": (torque, force_unit),
            f"{name}.power": (v_t * i_cmd, "W"),
            f"{name}.loss_resistive": (s.Ra * i_cmd**2, "W"), f"{name}.loss_mechanical": (0 * w, "W"),
        }
        return MotorTerms(0 if locked else torque, [], outputs, 0, 0)
    friction = s.b * w + s.tau_c * ca.tanh(w / s.w_s)
    generated = s.N * s.Kb * current
    shaft = generated - s.N * friction - s.N**2 * s.J * qdd
    u, v_t = driver_output(motor, s, vin, current)
    row = s.La * current_rate + s.Ra * current + s.Ka * w - v_t
    outputs = {
        f"{name}.i": (current, "A"), f"{name}.v": (v_t, "V"), f"{name}.vin": (vin, "V"),
        f"{name}.torque": (generated, force_unit), f"{name}.shaft_torque": (shaft, force_unit),
        f"{name}.power": (v_t * current, "W"),
        f"{name}.loss_resistive": (s.Ra * current**2, "W"),
        f"{name}.loss_mechanical": (friction * w, "W"),
        f"{name}.emf_mismatch": ((s.Ka - s.Kb) * w * current, "W"),
    }
    if motor.driver.type == "current_feedback":
        outputs[f"{name}.amplifier"] = (u, "V")
    return MotorTerms(0 if locked else shaft, [row], outputs,
                      0.5 * s.J * w**2, 0.5 * s.La * current**2)
