"""Joint limits (a spec's ``limits``, a URDF's ``<limit>``) checked on a simulation result.

A limit is never a clamp in the model: the motion a simulation predicts may leave the
joint's range, exceed its rated speed or ask more effort than its actuator gives, and that
is what a designer sizing motors and gears needs to see. :func:`limit_violations` lists
each limit a result exceeds, with how far and when.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LimitViolation:
    """One limit a run exceeded.

    Attributes
    ----------
    joint : str
    quantity : {"position", "velocity", "effort"}
    signal : str
        The result column checked (``<joint>.q``, ``<joint>.qd``, ``<joint>.torque``).
    bound : float
        The limit exceeded (the lower or upper position, or the velocity or effort bound) in
        SI units [rad, m, rad/s, m/s, N m or N].
    worst : float
        The signal's value farthest beyond the bound.
    t_first, t_worst : float
        When it first left the limit and when it was farthest beyond it [s].
    """

    joint: str
    quantity: str
    signal: str
    bound: float
    worst: float
    t_first: float
    t_worst: float

    def __str__(self) -> str:
        return (f"{self.signal} {self.worst:.6g} beyond its {self.quantity} limit {self.bound:.6g} "
                f"(from t = {self.t_first:.6g} s, farthest at {self.t_worst:.6g} s)")


def limit_violations(model, result) -> list:
    """Every joint limit of ``model``'s spec that ``result`` exceeds (spec joint order).

    Velocity and effort limits bound the magnitude (``|qd| <= velocity``, ``|torque| <=
    effort``; the effort is the joint's applied generalized force, ``<joint>.torque``: the
    motors' shaft torque and the force elements'). Samples are the result's output times,
    so a brief excursion between two of them is not seen.
    """
    out = []
    for j in model.spec.joints:
        lim = j.limits
        if lim is None:
            continue
        checks = []
        if lim.position is not None:
            lower, upper = lim.position
            checks += [("position", f"{j.name}.q", lower, -1.0), ("position", f"{j.name}.q", upper, 1.0)]
        if lim.velocity is not None:
            checks.append(("velocity", f"{j.name}.qd", lim.velocity, 0.0))
        if lim.effort is not None:
            checks.append(("effort", f"{j.name}.torque", lim.effort, 0.0))
        for quantity, signal, bound, side in checks:
            if signal not in result:
                continue
            values = np.asarray(result[signal], dtype=float)
            excess = (values - bound) * side if side else np.abs(values) - bound
            over = np.flatnonzero(excess > 0)
            if over.size == 0:
                continue
            k = int(over[np.argmax(excess[over])])
            out.append(LimitViolation(j.name, quantity, signal, float(bound if side else np.copysign(bound, values[k])),
                                      float(values[k]), float(result.t[over[0]]), float(result.t[k])))
    return out
