"""What the entries of a model's state ``x`` and input ``u`` are: names, units, kinds.

``x = [q, v, I, ...]``: the joint coordinates, the joint velocities, the motor currents
(motor mode), then what a loop formulation adds (multipliers; the tangent-space form's
accelerations). Decisions where the seed is silent:

- The motor current, not the armature charge, is the electrical state, so no charge
  coordinate can reach the integrator's error test.
- With ``La = 0`` a current is algebraic (index 1) and kept out of the error test.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Names of a free joint's 7 coordinates (position, unit quaternion w x y z) and 6
#: velocities (angular, then linear, in the child frame).
FREE_Q_NAMES = ("px", "py", "pz", "qw", "qx", "qy", "qz")
FREE_V_NAMES = ("wx", "wy", "wz", "vx", "vy", "vz")


@dataclass(frozen=True)
class StateInfo:
    """One entry of x.

    Attributes
    ----------
    name : str
        Signal name, e.g. ``j1.q``, ``j1.qd``, ``m1.i``.
    unit : str
    kind : {"q", "v", "i", "lambda", "mu", "a"}
    algebraic : bool
        True when x' of this entry does not appear in F.
    error_test : bool
        Whether the integrator's local error test includes it.
    """

    name: str
    unit: str
    kind: str
    algebraic: bool = False
    error_test: bool = True


@dataclass(frozen=True)
class InputInfo:
    """One driver input: name ``<motor>.vin``, unit and its nominal signal."""

    name: str
    unit: str
    signal: object


def joint_units(joint_type: str) -> tuple[str, str]:
    """SI units of a 1-DOF joint's coordinate and rate."""
    return ("rad", "rad/s") if joint_type == "revolute" else ("m", "m/s")


def free_units(name: str) -> str:
    """SI unit of a free joint's coordinate or velocity named ``name`` (FREE_*_NAMES)."""
    return {"p": "m", "q": "1", "w": "rad/s", "v": "m/s"}[name[0]]


def mechanism_states(tree) -> list[StateInfo]:
    """The q entries, then the v entries, of every moving joint, in tree order."""
    qs, vs = [], []
    for lk in tree.links:
        j = lk.joint
        if lk.nq == 0:
            continue
        if j.type == "free":
            qs += [StateInfo(f"{j.name}.{c}", free_units(c), "q") for c in FREE_Q_NAMES]
            vs += [StateInfo(f"{j.name}.{c}", free_units(c), "v") for c in FREE_V_NAMES]
        else:
            q_unit, v_unit = joint_units(j.type)
            qs.append(StateInfo(f"{j.name}.q", q_unit, "q"))
            vs.append(StateInfo(f"{j.name}.qd", v_unit, "v"))
    return qs + vs


def current_states(spec) -> list[StateInfo]:
    """One current per motor in motor mode (algebraic where ``La = 0``); none in ideal mode."""
    if spec.mode != "motor":
        return []
    return [StateInfo(f"{m.name}.i", "A", "i", algebraic=m.La == 0, error_test=m.La != 0) for m in spec.motors]


def loop_states(extra) -> list[StateInfo]:
    """The states a loop formulation adds, ``(name, unit, kind)`` each: algebraic (no x'
    in F) and outside the error test (index-2 multipliers, accelerations)."""
    return [StateInfo(name, unit, kind, algebraic=True, error_test=False) for name, unit, kind in extra]
