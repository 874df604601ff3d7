"""Running a compiled model: :func:`compile` makes a :class:`Simulator`, whose
``simulate`` and ``closed_loop`` return a :class:`Result` of named signals."""

from emdyn.sim.closed_loop import StateView
from emdyn.sim.result import Result, SolverInfo
from emdyn.sim.simulator import Simulator, as_signal, compile

__all__ = ["compile", "Simulator", "Result", "SolverInfo", "StateView", "as_signal"]
