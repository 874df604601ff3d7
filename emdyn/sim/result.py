"""Result of one simulation: named signals in SI units (their names: README.md, "Use from Python")."""

from __future__ import annotations

import difflib
import functools
import io
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emdyn.errors import warn
from emdyn.files import replace_atomically


@dataclass(frozen=True)
class SolverInfo:
    """How a result was computed: status, tolerances and the integrator's counters."""

    status: str
    message: str
    rtol: float
    atol: tuple
    stats: dict
    model_seconds: float = float("nan")
    total_seconds: float = float("nan")

    @classmethod
    def of_run(cls, status: str, message: str, rtol: float, atol: tuple, stats: dict, model_seconds: float,
               total_seconds: float) -> SolverInfo:
        """The same object as the constructor makes, in one step: the frozen dataclass's
        ``__init__`` sets the 7 fields one ``object.__setattr__`` at a time, a visible share
        of a short simulation, and every simulation makes one (benchmarks/README.md,
        "Design measurements: Python overhead of a simulation")."""
        info = object.__new__(cls)
        info.__dict__.update(status=status, message=message, rtol=rtol, atol=atol, stats=stats,
                             model_seconds=model_seconds, total_seconds=total_seconds)
        return info


#: The name of the times in ``result[...]`` and in the first CSV column.
TIME = "t"
#: Rows formatted at a time by :meth:`Result.to_csv` (a few MB of text).
CSV_BLOCK_ROWS = 10_000


def rate_unit(unit: str) -> str:
    """The unit of a signal's time derivative: rad/s -> rad/s^2, A -> A/s, "" -> 1/s."""
    if unit.endswith("/s"):
        return unit[:-2] + "/s^2"
    return f"{unit}/s" if unit else "1/s"


@functools.lru_cache(maxsize=64)
def _signal_index(output_names: tuple, state_names: tuple, states_first: bool = False) -> dict:
    """name -> (array, column) of a result; shared by all results of one model (read only).
    ``states_first``: a name that is a state and an output reads the state (the same numbers,
    without evaluating every output)."""
    index = {n: ("y", i) for i, n in enumerate(output_names)}
    for i, n in enumerate(state_names):
        if states_first:
            index[n] = ("x", i)
        else:
            index.setdefault(n, ("x", i))
        index[f"der({n})"] = ("xd", i)
    return index


def _warn_non_finite(model: str, t, output_names, y) -> None:
    """Warn once per Result when an output is NaN or infinite at some output time: the
    integrator never evaluates the model there (the dense output interpolates states), so
    an input undefined at an isolated time, ``(t - 1)/(t - 1)`` at t = 1 s, reaches only the
    outputs, and the run is complete."""
    bad = ~np.isfinite(y)
    if not bad.any():
        return
    cols = np.flatnonzero(bad.any(axis=0))
    first = int(np.flatnonzero(bad[:, cols[0]])[0])
    names = ", ".join(f"'{output_names[c]}'" for c in cols[:4]) + (", ..." if len(cols) > 4 else "")
    warn(f"'{model}': {int(bad.sum())} output values are not finite, in {names}; the first, "
         f"'{output_names[cols[0]]}' = {y[first, cols[0]]}, at t = {t[first]:.10g} s (an input or "
         "expression undefined there?)", RuntimeWarning)


def _read_only(a) -> np.ndarray:
    """``a`` as an array no one can write through (a view, made read-only: editing a
    result's states would change the outputs computed from them later)."""
    a = np.asarray(a)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


class Result:
    """Time histories of a model's states and outputs. Read-only.

    Signals are named ``<element>.<quantity>`` (``j1.q``, ``m1.i``, ``tip.x``,
    ``energy.kinetic``...). ``result["m1.i"]`` is an array over ``result.t``.

    The outputs ``y`` may be given as a function that computes them from the states:
    it runs once, when an output is first read (a simulation then costs only the
    integration, as for an integrator that returns states; evaluating every output at
    every output time is a sizeable fraction of the integration: benchmarks/README.md,
    "Design measurements: Lazy outputs").

    Attributes
    ----------
    model : str
    mode : {"motor", "ideal"}
    t : ndarray
        Output times [s].
    x, xd : ndarray
        States and their derivatives, shape (len(t), nx), columns ``state_names``.
    y : ndarray
        Outputs, shape (len(t), ny), columns ``output_names``.
    solver : SolverInfo
    complete : bool
        False for the partial result of a failed run.
    states_exact : bool
        The outputs named like a state equal that state bitwise (a loop-free model: no output
        projection), so reading one (``result["j1.q"]``) reads the state and evaluates no
        output.
    output_groups : tuple of (int, int)
        Column ranges of ``y`` a lazy ``y`` function computes one at a time (called with the
        group's index): reading ``result["m1.torque"]`` evaluates only its group. Empty: the
        function computes all outputs.
    """

    __slots__ = ("model", "mode", "t", "state_names", "x", "xd", "output_names", "output_units", "_y",
                 "_y_source", "solver", "complete", "driven_joints", "_index", "states_exact", "output_groups",
                 "_y_blocks")

    def __init__(self, model: str, mode: str, t, state_names, x, xd, output_names, output_units,
                 y: np.ndarray | Callable[[], np.ndarray], solver: SolverInfo, complete: bool = True,
                 driven_joints: tuple = (), states_exact: bool = False, output_groups: tuple = ()):
        put = object.__setattr__  # the class is read-only; __init__ alone writes
        state_names, output_names = tuple(state_names), tuple(output_names)
        t, x, xd = (_read_only(a) for a in (t, x, xd))  # the outputs are computed from them later
        put(self, "model", model)
        put(self, "mode", mode)
        put(self, "t", t)
        put(self, "state_names", state_names)
        put(self, "x", x)
        put(self, "xd", xd)
        put(self, "output_names", output_names)
        put(self, "output_units", tuple(output_units))
        put(self, "solver", solver)
        put(self, "complete", complete)
        put(self, "driven_joints", tuple(driven_joints))
        lazy = callable(y)
        put(self, "_y", None if lazy else _read_only(y))
        put(self, "_y_source", y if lazy else None)
        put(self, "states_exact", bool(states_exact))
        put(self, "output_groups", tuple(output_groups) if callable(y) else ())
        put(self, "_y_blocks", {})
        put(self, "_index", _signal_index(output_names, state_names, bool(states_exact)))

    def __setattr__(self, name, value):
        raise AttributeError(f"Result is read-only (tried to set '{name}')")

    def __reduce__(self):
        """Pickle (and copy) by the constructor's arguments, the outputs computed first: a
        lazy output function holds the compiled library, which cannot travel (results of
        a sweep run in worker processes come back this way)."""
        return (Result, (self.model, self.mode, self.t, self.state_names, self.x, self.xd, self.output_names,
                         self.output_units, self.y, self.solver, self.complete, self.driven_joints,
                         self.states_exact))

    def __repr__(self) -> str:
        return (f"Result(model={self.model!r}, mode={self.mode!r}, {len(self.t)} times "
                f"{self.t[0] if len(self.t) else 0:g}..{self.t[-1] if len(self.t) else 0:g} s, "
                f"{len(self.state_names)} states, {len(self.output_names)} outputs, complete={self.complete})")

    @property
    def y(self) -> np.ndarray:
        """Outputs, shape (len(t), ny), columns ``output_names`` (computed on first use)."""
        if self._y is None:
            if self.output_groups and self._y_blocks:  # the groups not read yet, then side by side
                y = np.hstack([self._block(g) for g in range(len(self.output_groups))])
            else:  # all in one pass over the times (the source's default group, -1: all)
                y = np.asarray(self._y_source(), dtype=float)
            if y.shape != (len(self.t), len(self.output_names)):
                raise ValueError(f"the outputs of '{self.model}' came back with shape {y.shape}, expected "
                                 f"{(len(self.t), len(self.output_names))}")
            object.__setattr__(self, "_y", _read_only(y))
            object.__setattr__(self, "_y_source", None)
            if not self._y_blocks:  # (a group read before is checked when it was computed)
                _warn_non_finite(self.model, self.t, self.output_names, y)
            self._y_blocks.clear()
        return self._y

    def _block(self, g: int) -> np.ndarray:
        """The outputs of group ``g`` (computed on its first read)."""
        if g not in self._y_blocks:
            a, b = self.output_groups[g]
            block = np.asarray(self._y_source(g), dtype=float)
            if block.shape != (len(self.t), b - a):
                raise ValueError(f"the outputs {a}..{b - 1} of '{self.model}' came back with shape {block.shape}, "
                                 f"expected {(len(self.t), b - a)}")
            self._y_blocks[g] = _read_only(block)
            _warn_non_finite(self.model, self.t, self.output_names[a:b], block)
        return self._y_blocks[g]

    @property
    def names(self) -> tuple:
        """Every signal name (outputs, then states not among them, then ``der(state)``)."""
        return tuple(self._index)

    def __contains__(self, name) -> bool:
        return name in self._index

    def _where(self, name: str) -> tuple:
        """(array, column) of signal ``name``, or KeyError with the nearest names."""
        try:
            return self._index[name]
        except KeyError:
            close = [f"'{c}'" for c in difflib.get_close_matches(str(name), self._index, n=3, cutoff=0.5)]
            hint = f"; did you mean {' or '.join(close)}?" if close else ""
            raise KeyError(f"no signal '{name}' in the result of '{self.model}'{hint} "
                           f"(see result.names for all {len(self._index)})") from None

    def __getitem__(self, name) -> np.ndarray:
        """``result["m1.i"]``: one signal over ``t``; ``result["t"]`` the times; a list of
        names gives their columns side by side, shape (len(t), len(names))."""
        if isinstance(name, (list, tuple)):
            return np.column_stack([self[n] for n in name]) if name else np.zeros((len(self.t), 0))
        if not isinstance(name, str):
            raise TypeError(f"a Result is indexed by signal name, result['m1.i'], or a list of names, not by "
                            f"{type(name).__name__}; slice the arrays (result.t, result.x, result.y) instead")
        if name == TIME:
            return self.t
        where, i = self._where(name)
        if where == "y" and self._y is None and self.output_groups:  # its group only
            g = next(k for k, (a, b) in enumerate(self.output_groups) if a <= i < b)
            return self._block(g)[:, i - self.output_groups[g][0]]
        return getattr(self, where)[:, i]

    def unit(self, name: str) -> str:
        """SI unit of a signal (``der(x)``: x's per second; "" for a state that is no
        output and has no unit known here)."""
        if name == TIME:
            return "s"
        where, i = self._where(name)
        if where == "y":
            return self.output_units[i]
        if where == "x" and name in self.output_names:  # a state read as itself (states_exact)
            return self.output_units[self.output_names.index(name)]
        if where == "xd":
            state = self.state_names[i]
            return rate_unit(self.unit(state)) if state in self._index else ""
        return ""

    def to_csv(self, path=None) -> str | None:
        """CSV with header ``t,<outputs...>`` (the outputs cover every state but those a
        closed loop's formulation adds: the multipliers ``mu``, the tangent-space form's
        accelerations), every number with 17 significant digits.

        With ``path``, the file is written in blocks of CSV_BLOCK_ROWS rows (memory stays
        proportional to a block, not to the result) and replaces ``path`` only once whole:
        a failed write leaves an earlier file as it was. Returns None then; without
        ``path``, returns the text.
        """
        if path is None:
            buf = io.StringIO()
            self._write_csv(buf)
            return buf.getvalue()
        with replace_atomically(path) as fh:
            self._write_csv(fh)
        return None

    def _write_csv(self, fh) -> None:
        fh.write(",".join(["t", *self.output_names]) + "\n")
        y = self.y
        for start in range(0, len(self.t), CSV_BLOCK_ROWS):
            block = np.column_stack([self.t[start:start + CSV_BLOCK_ROWS], y[start:start + CSV_BLOCK_ROWS]])
            np.savetxt(fh, block, delimiter=",", fmt="%.17g")

    def to_npz(self, path) -> None:
        """Save ``t``, ``x``, ``xd``, ``y`` and the names to a numpy ``.npz`` (replaced only
        once whole, as :meth:`to_csv`)."""
        with replace_atomically(path, "wb") as fh:
            np.savez(fh, t=self.t, x=self.x, xd=self.xd, y=self.y, state_names=np.array(self.state_names),
                     output_names=np.array(self.output_names), output_units=np.array(self.output_units))
