"""The one exception family of emdyn.

Every error a user can provoke derives from :class:`EmdynError`, so
``except emdyn.EmdynError`` catches exactly emdyn's own failures and nothing else.
Messages follow MuJoCo's and Drake's pattern: what was wrong, where, what is valid.
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import dataclass


class EmdynError(Exception):
    """Base class of all emdyn errors."""


@dataclass(frozen=True)
class SpecIssue:
    """One problem found in a spec.

    Attributes
    ----------
    file : str
        Path of the YAML file the problem is in.
    line : int or None
        1-based line of the offending node, when known.
    field : str
        Dotted field path, e.g. ``motors.m1.gear``.
    message : str
        What is wrong and what would be valid.
    """

    file: str
    line: int | None
    field: str
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return f"{where}: {self.field}: {self.message}"


class SpecError(EmdynError):
    """A spec is invalid. Carries every problem found, not just the first.

    Attributes
    ----------
    issues : tuple of SpecIssue
    """

    def __init__(self, issues):
        self.issues = tuple(issues)
        n = len(self.issues)
        head = f"{n} problem{'s' if n != 1 else ''} in spec"
        super().__init__(head + ":\n" + "\n".join(f"  {i}" for i in self.issues))


class ExpressionError(EmdynError):
    """An input expression is outside the whitelisted grammar.

    Attributes
    ----------
    text : str
        The expression as written.
    column : int
        0-based column of the offending token.
    """

    def __init__(self, message: str, text: str, column: int):
        self.text = text
        self.column = column
        self.reason = message
        super().__init__(f"{message} at column {column + 1} of '{text}'")


class AssemblyError(EmdynError):
    """The closure constraints of a loop cannot be satisfied near the given positions.

    Attributes
    ----------
    loops : tuple of str
        Cut joints whose rows remain violated.
    residual : float
        max |Phi| reached [m or rad].
    """

    def __init__(self, message, loops=(), residual=float("nan")):
        self.loops = tuple(loops)
        self.residual = residual
        super().__init__(message)


class CompileError(EmdynError):
    """The C compiler failed. ``stderr`` holds the compiler's own output."""

    def __init__(self, message: str, command: list[str] | None = None, stderr: str = ""):
        self.command = list(command or [])
        self.stderr = stderr
        text = message
        if self.command:
            text += "\ncommand: " + " ".join(self.command)
        if stderr:
            text += "\ncompiler output:\n" + stderr
        super().__init__(text)


class SimulationError(EmdynError):
    """A simulation failed. Says when and why and keeps the trajectory so far.

    Attributes
    ----------
    t : float
        Time [s] the integrator reached.
    reason : str
        Status name and message from the integrator.
    result : object or None
        The :class:`emdyn.sim.Result` up to ``t``.
    """

    def __init__(self, message: str, t: float, reason: str, result=None):
        self.t = t
        self.reason = reason
        self.result = result
        super().__init__(message)


class ComparisonError(SimulationError):
    """One run of a motor/ideal-torque comparison failed (``emdyn compare``).

    Attributes
    ----------
    run : str
        ``"motor"`` or ``"ideal"``: the run that failed; ``t``, ``reason`` and ``result``
        (its trajectory so far) are that run's, as in :class:`SimulationError` (t = 0 and
        no result when it failed before integrating, at its consistent start).
    completed : dict
        ``{run: Result}`` of the runs that did finish (the motor run when the ideal one failed).
    """

    def __init__(self, run: str, error: EmdynError, completed=None):
        self.run = run
        self.completed = dict(completed or {})
        if isinstance(error, SimulationError):
            super().__init__(f"{run} run: {error}", error.t, error.reason, error.result)
        else:  # it failed before integrating (its consistent start): nothing computed
            super().__init__(f"{run} run: {error}", 0.0, f"{type(error).__name__}: {error}", None)


class OptimizationError(EmdynError):
    """An optimal-input problem failed; carries the solver status and best iterate."""


_PACKAGE = os.path.dirname(os.path.abspath(__file__)) + os.sep


def warn(message: str, category=UserWarning) -> None:
    """``warnings.warn`` with the ``stacklevel`` of the first frame outside this package:
    the user's ``emdyn.load(...)`` or ``res["m1.v"]``, not a line of emdyn."""
    frame, level = sys._getframe(1), 2
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)
