"""A motor's spec input -> the driver-input signal ``V_in(t)`` [V].

Torque commands (``command: torque``) are scaled to volts here by the driver's ideal gain
(:func:`~emdyn.electrical.motor.command_gain`: with current feedback seed Eq. 15 with
Eq. 24, ``V_in = T R1 / (N Kb)``; with a voltage driver the stall current's
``T Ra / (N Kb)``), with the spec's own numbers: the voltage is what the hardware
receives, so a later parameter override of the gear changes the torque, not the voltage.
"""

from __future__ import annotations

from emdyn.electrical import signals as sig
from emdyn.electrical.motor import command_gain
from emdyn.spec import expressions as ex
from emdyn.spec.schema import ConstantInput, ExpressionInput, SineInput, StepInput, TableInput


def input_signal(motor) -> sig.Signal:
    """The signal of ``motor.input`` in volts."""
    k = 1.0 / command_gain(motor) if motor.command == "torque" else 1.0
    inp = motor.input
    if isinstance(inp, ConstantInput):
        return sig.constant(k * inp.value)
    if isinstance(inp, StepInput):
        return sig.step(inp.times, [k * v for v in inp.levels], k * inp.initial)
    if isinstance(inp, TableInput):
        return sig.TableSignal(tuple(inp.times), tuple(k * v for v in inp.values), inp.interpolation)
    if isinstance(inp, SineInput):
        return sig.sine(k * inp.amplitude, inp.frequency, inp.phase, k * inp.offset, inp.kind)
    if isinstance(inp, ExpressionInput):
        expr = ex.parse_expression(inp.text)
        if k != 1.0:
            expr = ex.Bin("*", ex.Num(k), expr)
        return sig.ExpressionSignal.from_expr(expr)
    raise TypeError(f"unknown input type {type(inp).__name__}")
