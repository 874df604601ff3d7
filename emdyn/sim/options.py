"""Run options shared by :meth:`~emdyn.sim.simulator.Simulator.simulate` and the
closed loop: default tolerances, output grids and the bounds of a run's size.

Defaults (documented, not hidden): ``rtol = 1e-6``; ``atol = DEFAULT_ATOL`` in each
state's SI unit; 1001 equally spaced output times when neither ``dt`` nor ``t_eval`` is
given.
"""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

from emdyn.runtime.binding import STATUS_NAMES
from emdyn.runtime.headers import runtime_declarations

_SHARED = runtime_declarations().constants  # the values simulate.h gives the standalone programs too

DEFAULT_RTOL = 1e-6
#: bdf.h's BDF_BAD_INPUT: the C checked the arguments and did not start.
BAD_INPUT = STATUS_NAMES.index("BDF_BAD_INPUT")
#: Absolute tolerance [SI unit of each state: rad, m, rad/s, m/s, A].
DEFAULT_ATOL = 1e-8
DEFAULT_N_OUT = 1001
#: Closed loops: the corrector iterates until every closure row (Phi = 0 [m, rad],
#: J_c v = 0 [m/s, rad/s]) is below this, so constraints hold far below rtol.
DEFAULT_CONSTRAINT_TOL = float(_SHARED["EMDYN_DEFAULT_CONSTRAINT_TOL"])
#: Progress is reported (a terminal line, and Ctrl-C is seen) once a run has taken this long
#: [s of wall time].
PROGRESS_AFTER = 1.0
PROGRESS_STEPS = 100
#: A spacing that leaves less than this fraction of an interval before t_end divides it
#: (round-off of t_end / dt).
GRID_SLACK = float(_SHARED["EMDYN_GRID_SLACK"])
#: Most output times of a ``dt`` grid (10 million rows of robot3's 9 states and their
#: derivatives are 1.4 GB).
MAX_OUTPUT_TIMES = int(_SHARED["EMDYN_MAX_OUTPUT_TIMES"])
#: Output times may pass t_end by this much relative (round-off of times computed as
#: sums, e.g. an optimiser's grid): the run then ends at the last output time.
T_EVAL_SLACK = 1e-12


def positive_time(name: str, value) -> float:
    """A time argument [s] as a float: a finite number > 0 (not a bool, whose True is 1)."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        raise TypeError(f"`{name}` must be a number of seconds, got {type(value).__name__}")
    x = float(value)
    if not (x > 0 and math.isfinite(x)):
        raise ValueError(f"`{name}` must be a finite number > 0 [s], got {value!r}")
    return x


def output_grid(t_end: float, dt: float) -> np.ndarray:
    """Output times for a spacing ``dt`` [s]: ``k dt`` below ``t_end``, then ``t_end``.

    The last interval is shorter when ``dt`` does not divide ``t_end`` (3 s at 0.7 s:
    0, 0.7, 1.4, 2.1, 2.8, 3); a remainder below GRID_SLACK intervals counts as none, so
    3 s at 0.01 s gives 301 times. runtime/programs/main.c builds the same grid from the same
    expressions, so the standalone simulator writes the same times. Integer arguments are
    times like any other (an int grid would truncate the final 2.5 s to 2).
    """
    t_end, dt = positive_time("t_end", t_end), positive_time("dt", dt)
    intervals = t_end / dt - GRID_SLACK
    if not intervals < MAX_OUTPUT_TIMES:  # (inf for dt = 1e-320)
        raise ValueError(f"`dt` = {dt!r} s over `t_end` = {t_end!r} s would give {intervals:.3g} output intervals; "
                         f"at most {MAX_OUTPUT_TIMES:g}: give a larger dt")
    n_intervals = max(1, math.ceil(intervals))
    t_out = np.arange(n_intervals + 1, dtype=float) * dt
    t_out[-1] = t_end
    return t_out


def output_times(t_eval, t_end: float) -> np.ndarray:
    """``t_eval`` checked as a run's output times: a flat copy of non-decreasing finite
    doubles in [0, t_end] (past t_end by at most T_EVAL_SLACK relative), at most
    MAX_OUTPUT_TIMES + 1 of them. A copy: ``Result.t`` must not change with the caller's array."""
    try:
        t_out = np.array(t_eval, dtype=float).ravel()
    except (TypeError, ValueError):
        raise TypeError(f"`t_eval` must be a sequence of times [s], got {type(t_eval).__name__}") from None
    if not len(t_out):
        raise ValueError("`t_eval` is empty; give at least one output time in [0, t_end]")
    if len(t_out) > MAX_OUTPUT_TIMES + 1:
        raise ValueError(f"`t_eval` has {len(t_out)} output times; at most {MAX_OUTPUT_TIMES + 1}")
    bad = np.flatnonzero(~np.isfinite(t_out))
    if bad.size:
        raise ValueError(f"`t_eval`[{bad[0]}] = {t_out[bad[0]]} is not a finite time")
    back = np.flatnonzero(np.diff(t_out) < 0)
    if back.size:
        k = back[0]
        raise ValueError(f"`t_eval` must be non-decreasing: t_eval[{k + 1}] = {float(t_out[k + 1])!r} < "
                         f"t_eval[{k}] = {float(t_out[k])!r}")
    if t_out[0] < 0:
        raise ValueError(f"`t_eval` starts at {float(t_out[0])!r} s; output times must lie in [0, t_end]")
    if t_out[-1] > t_end + T_EVAL_SLACK * max(1.0, abs(t_end)):  # else the C would run on past t_end
        raise ValueError(f"`t_eval` runs to {float(t_out[-1])!r} s, past `t_end` = {t_end!r} s; output times must "
                         f"lie in [0, t_end]")
    return t_out
