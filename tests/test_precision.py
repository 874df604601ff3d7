"""The integrator's global error follows its tolerance (issue 19).

Global error: the largest ``|q - q_ref|`` over the joint coordinates and the output grid, with
``atol = 1e-2 rtol`` for every state (emdyn's default pair at rtol 1e-6). The reference is emdyn
at rtol 1e-12, checked against IDAS at rtol 1e-12 on the same residual. IDAS runs on emdyn's own
residual (benchmarks/peers.py: ``x' = z, 0 = F(t, x, z)``, exact Jacobian, the algebraic ``z``
out of the error test) at the same (rtol, atol): the bar is at most 2x its error.

The cause these guard against: the corrector accepted a step after one Newton iteration when
its estimate of the convergence rate, measured with a fresh Newton matrix many steps before,
said the iteration had converged. On the UR5 (100:1 gears: the joint-space Newton matrix drifts
by a contraction of 0.03 in 10 ms) the unconverged corrections built up a velocity error growing
~10 % per step between t = 0.3 and 0.45 s; the global error at rtol 1e-8 was 9.3e-7 rad, 33x
IDAS's. runtime/bdf.c now resets the estimate when cj changes, ages it at every step it is
carried, and refreshes the matrix after a slow iteration.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import emdyn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import peers  # noqa: E402  (the IDAS-on-emdyn's-residual runner the benchmarks use)

RTOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
ATOL_PER_RTOL = 1e-2
RTOL_REF = 1e-12
#: The issue's bars: the log-log slope of error against rtol, and the ratio to IDAS.
SLOPE_RANGE = (0.8, 1.2)
MAX_RATIO_TO_IDAS = 2.0


class Sweep:
    """emdyn and IDAS errors over :data:`RTOLS` on one model."""

    def __init__(self, path, t_end: float, n_intervals: int, backend: str = "auto", rtols=RTOLS):
        model = emdyn.load(path, backend=backend)
        self.sim = emdyn.compile(model)
        problem = peers.make_problem(model, t_end, n_intervals)
        inputs = "held" if len(problem.segments) > 1 else "signals"
        forms = peers.CasadiForms(model, problem, inputs=inputs)
        self.q = [k for k, s in enumerate(model.states) if s.kind == "q"]
        self.t_end, self.grid, self.rtols = t_end, problem.t_grid, rtols
        self.x_ref = self.emdyn(RTOL_REF).x
        self.idas = peers.SundialsRunner(forms, problem, "idas", jit=False)
        self.ref_vs_idas = self.error(self.idas_x(RTOL_REF))
        self.emdyn_errors = np.array([self.error(self.emdyn(r).x) for r in rtols])
        self.idas_errors = np.array([self.error(self.idas_x(r)) for r in rtols])

    def emdyn(self, rtol):
        return self.sim.simulate(self.t_end, t_eval=self.grid, rtol=rtol, atol=ATOL_PER_RTOL * rtol,
                                 max_steps=10**7)

    def idas_x(self, rtol):
        self.idas.prepare(rtol, ATOL_PER_RTOL * rtol)
        return self.idas.run()

    def error(self, x) -> float:
        return float(np.abs(x[:, self.q] - self.x_ref[:, self.q]).max())

    def slope(self) -> float:
        return float(np.polyfit(np.log10(self.rtols), np.log10(self.emdyn_errors), 1)[0])


@pytest.fixture(scope="module")
def robot3():
    return Sweep(ROOT / "specs" / "robot3.yaml", 3.0, 1200)


@pytest.fixture(scope="module")
def pendulum():
    return Sweep(ROOT / "specs" / "pendulum.yaml", 2.0, 1000)


@pytest.mark.parametrize("case", ["robot3", "pendulum"])
def test_the_reference_agrees_with_idas(case, request):
    sweep = request.getfixturevalue(case)
    assert sweep.ref_vs_idas < 1e-10, sweep.ref_vs_idas


@pytest.mark.parametrize("case", ["robot3", "pendulum"])
def test_error_is_at_most_twice_idas_at_every_rtol(case, request):
    sweep = request.getfixturevalue(case)
    ratio = sweep.emdyn_errors / sweep.idas_errors
    assert ratio.max() <= MAX_RATIO_TO_IDAS, dict(zip(sweep.rtols, ratio.round(2)))


def test_robot3_error_is_proportional_to_rtol(robot3):
    lo, hi = SLOPE_RANGE
    assert lo <= robot3.slope() <= hi, (robot3.slope(), robot3.emdyn_errors)


@pytest.mark.xfail(strict=True, reason="the pendulum's error falls faster than rtol (slope 1.26 over "
                   "1e-4..1e-10, IDAS 1.17): issue 19's upper bound is not met there")
def test_pendulum_error_is_proportional_to_rtol(pendulum):
    lo, hi = SLOPE_RANGE
    assert lo <= pendulum.slope() <= hi, (pendulum.slope(), pendulum.emdyn_errors)


def test_pendulum_error_falls_at_least_as_fast_as_rtol(pendulum):
    assert pendulum.slope() >= SLOPE_RANGE[0], (pendulum.slope(), pendulum.emdyn_errors)


def test_a_drifting_newton_matrix_does_not_stall_the_error_on_the_ur5():
    """The UR5 of the issue at rtol 1e-7..1e-9: 33x IDAS's error at rtol 1e-8 before the fix."""
    sweep = Sweep(ROOT / "tests" / "data" / "ur5_be343j.yaml", 2.0, 1000, backend="kernel",
                  rtols=(1e-7, 1e-8, 1e-9))
    assert sweep.ref_vs_idas < 1e-10, sweep.ref_vs_idas
    ratio = sweep.emdyn_errors / sweep.idas_errors
    assert ratio.max() <= MAX_RATIO_TO_IDAS, dict(zip(sweep.rtols, ratio.round(2)))
    # and the error keeps falling with rtol (it plateaued at 2-4e-6 rad)
    assert np.all(np.diff(sweep.emdyn_errors) < 0), sweep.emdyn_errors


@pytest.mark.parametrize("spec", ["fourbar", "slider_crank"])
def test_a_loop_model_starts_at_the_tightest_reference_tolerance(spec):
    """At rtol 1e-12, atol 1e-14 the consistent initialisation's line search failed on the
    four-bar (scaled step 0.017: the multipliers' round-off); a step at the round-off of the
    unknowns is converged now."""
    res = emdyn.compile(emdyn.load(ROOT / "specs" / f"{spec}.yaml")).simulate(
        0.02, dt=0.01, rtol=RTOL_REF, atol=ATOL_PER_RTOL * RTOL_REF, max_steps=10**6)
    assert res.solver.stats["t_reached"] == 0.02
    assert np.isfinite(res.x).all()
