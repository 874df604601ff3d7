"""Run options shared by :meth:`~emdyn.sim.simulator.Simulator.simulate` and the
closed loop: default tolerances, output grids and the bounds of a run's size.

Defaults (documented, not hidden): ``rtol = 1e-6``; ``atol = DEFAULT_ATOL`` in each
state's SI unit; 1001 equally spaced output times when neither ``dt`` nor ``t_eval`` is
given.
"""

from __future__ import annotations

import math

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


def output_grid(t_end: float, dt: float) -> np.ndarray:
    """Output times for a spacing ``dt`` [s]: ``k dt`` below ``t_end``, then ``t_end``.

    The last interval is shorter when ``dt`` does not divide ``t_end`` (3 s at 0.7 s:
    0, 0.7, 1.4, 2.1, 2.8, 3); a remainder below GRID_SLACK intervals counts as none, so
    3 s at 0.01 s gives 301 times. runtime/programs/main.c builds the same grid from the same
    expressions, so the standalone simulator writes the same times.
    """
    intervals = t_end / dt - GRID_SLACK
    if not intervals < MAX_OUTPUT_TIMES:  # (inf for dt = 1e-320)
        raise ValueError(f"`dt` = {dt!r} s over `t_end` = {t_end!r} s would give {intervals + 1:.3g} output times; "
                         f"at most {MAX_OUTPUT_TIMES:g}: give a larger dt")
    n_intervals = max(1, math.ceil(intervals))
    t_out = np.arange(n_intervals + 1) * dt
    t_out[-1] = t_end
    return t_out
