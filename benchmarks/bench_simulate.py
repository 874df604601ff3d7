"""Simulation benchmark (issue 3): emdyn against CasADi/SUNDIALS and scipy on robot3.

Times ``specs/robot3.yaml`` over 3 s for

- emdyn (its C BDF integrator, ``Simulator.simulate``),
- CasADi ``integrator`` with IDAS (semi-explicit DAE, exact Jacobian, ``suppress_algebraic``)
  and CVODES (explicit ODE, exact Jacobian), each on SX functions interpreted by CasADi's
  virtual machine and on C compiled by the integrator's own ``jit`` option (gcc),
- scipy ``solve_ivp`` BDF and Radau calling the compiled explicit ODE and its Jacobian,

over a work-precision sweep of rtol (``atol = ATOL_PER_RTOL * rtol`` for every method and
state). Accuracy is the largest ``|q - q_ref|`` over the joint angles and the output grid, with
``q_ref`` from emdyn at ``RTOL_REF`` cross-checked against IDAS at the same tolerance. The
headline compares each method at the loosest swept rtol whose error is at most emdyn's at
rtol 1e-6. The peers integrate segment by segment between the input steps (see peers.py).

It also measures emdyn's compile times (cold cache, runtime and model library separately),
the cache-hit time, the share of run time inside generated model code and the Python cost of
one CasADi Function call, and writes everything between the ``bench_simulate`` markers of
``benchmarks/README.md``.

Usage
-----
    python benchmarks/bench_simulate.py            # full: 7 repetitions, 13 tolerances
    python benchmarks/bench_simulate.py --quick    # smoke run (< 60 s)
    python benchmarks/bench_simulate.py --no-write # print the section instead of writing it
"""

from __future__ import annotations

import argparse
import datetime
import gc
import os
import platform
import random
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
import scipy

import emdyn

import peers

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "robot3.yaml"
README = ROOT / "benchmarks" / "README.md"
SECTION_START, SECTION_END = "<!-- bench_simulate:start -->", "<!-- bench_simulate:end -->"

T_END = 3.0  # [s]
#: Output grid intervals: dt = 2.5 ms, so the input steps at 1 s and 2 s are grid times.
N_INTERVALS = 1200
RTOL_HEADLINE = 1e-6
#: Tolerance of the reference solution (emdyn, cross-checked by IDAS).
RTOL_REF = 1e-11
#: atol = ATOL_PER_RTOL * rtol [rad, rad/s, A] for every method: 1e-8 at rtol 1e-6, emdyn's default.
ATOL_PER_RTOL = 1e-2
#: Work-precision sweeps: half decades (full) or decades (quick) from 1e-4 to 1e-10.
SWEEP_FULL = tuple(float(f"{10.0 ** (-k / 2):.3g}") for k in range(8, 21))
SWEEP_QUICK = (1e-4, 1e-6, 1e-8, 1e-10)
REPS_FULL, REPS_QUICK = 7, 3
#: Repetitions of the headline timing (every method at its equal-accuracy tolerance).
HEADLINE_REPS_FULL, HEADLINE_REPS_QUICK = 15, 3
#: Back-to-back headline timing: rounds, and calls per method per round (the first of each
#: block is a warm-up and not recorded).
B2B_ROUNDS_FULL, B2B_ROUNDS_QUICK = 5, 2
B2B_CALLS = 6
#: Seed of the interleaved rounds' random method order (the same order in every run).
INTERLEAVE_SEED = 20261212
#: Rounds of the "right after each method" timing: emdyn and the fastest SUNDIALS variant
#: timed right after one call of each method.
AFTER_REPS_FULL, AFTER_REPS_QUICK = 15, 3
COMPILE_REPS_FULL, COMPILE_REPS_QUICK = 3, 1
CACHE_HIT_REPS = 20
#: Calls per timing loop of the Python -> CasADi Function overhead measurement.
CALL_LOOP = 5000

#: The issue's targets.
TARGET_SUNDIALS_SPEEDUP = 5.0
TARGET_SCIPY_BDF_SPEEDUP = 100.0
TARGET_MODEL_SHARE = 0.5
TARGET_COMPILE_SECONDS = 1.0
TARGET_CACHE_HIT_SECONDS = 0.05

EMDYN = "emdyn (C BDF)"
SCIPY_BDF = "scipy BDF (C via external)"


# -- runners ----------------------------------------------------------------------------
class EmdynRunner:
    """emdyn's compiled simulator with the same interface as the peers' runners."""

    name = EMDYN

    def __init__(self, sim, problem: peers.Problem):
        self.sim, self.problem = sim, problem
        self.rtol = self.atol = None
        self._counts = {}
        #: C integration times [s] (``res.solver.total_seconds``) of the runs so far.
        self.c_seconds: list = []

    def prepare(self, rtol: float, atol: float) -> float:
        self.rtol, self.atol = rtol, atol
        self.c_seconds = []
        return 0.0

    def run(self, count: bool = False) -> np.ndarray:
        res = self.sim.simulate(T_END, t_eval=self.problem.t_grid, rtol=self.rtol, atol=self.atol)
        self.c_seconds.append(res.solver.total_seconds)
        if count:
            st = res.solver.stats
            self._counts = {"steps": st["steps"], "f_evals": st["residual_evals"], "jac_evals": st["newton_evals"]}
        return res.x

    def counts(self) -> dict:
        return dict(self._counts)


@dataclass
class Point:
    """One method at one tolerance."""

    rtol: float
    error: float | None = None  # None: the run failed
    seconds: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    failure: str = ""
    #: emdyn only: C integration times [s] of the same runs (``res.solver.total_seconds``).
    c_seconds: list = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.seconds)

    @property
    def spread(self) -> float:
        """max/min - 1 over the repetitions: a noise indicator."""
        return max(self.seconds) / min(self.seconds) - 1.0


# -- measurements ---------------------------------------------------------------------------
def angle_error(x: np.ndarray, x_ref: np.ndarray, q_rows) -> float:
    """Largest |q - q_ref| [rad] over the joint angles and the output grid."""
    return float(np.max(np.abs(x[:, q_rows] - x_ref[:, q_rows])))


def time_interleaved(runners, points: dict, reps: int) -> None:
    """``reps`` timed rounds of every runner, each round in a new (seeded) random order, so
    that slow drifts of a shared machine hit all methods alike and each method follows a mix
    of the others (a rotating order would put every method after the same predecessor in
    every round); wall times go to ``points[name].seconds``. As in
    :mod:`timeit`, Python's garbage collector is paused during each timed call, for every
    method: otherwise whichever call happens to trigger a collection of the objects the
    others left (CasADi's, mostly) pays for it. (Not collected before each call either: a
    collection frees memory that the allocator returns to the system, and the next call's
    output arrays then pay page faults, ~57 us for two 1201 x 9 arrays here.)"""
    order = random.Random(INTERLEAVE_SEED)
    for _ in range(reps):
        for r in order.sample(runners, len(runners)):
            gc.disable()
            try:
                started = time.perf_counter()
                r.run()
                points[r.name].seconds.append(time.perf_counter() - started)
            finally:
                gc.enable()
    for r in runners:
        points[r.name].c_seconds = list(getattr(r, "c_seconds", []))


def time_back_to_back(runners, points: dict, rounds: int, calls: int) -> None:
    """Each method ``calls`` times in a row, as :mod:`timeit` repeats one statement, the
    methods' blocks in rotating order over ``rounds`` rounds; the first call of a block
    finds the caches the method before it left and is not recorded. This is a loop of
    simulations (a sweep, an optimisation) as a user runs it; :func:`time_interleaved` is a
    single call after other work, which costs a fast method relatively more (robot3: ~0.2 ms
    of Python and ~0.1 ms of C more right after a scipy run)."""
    for k in range(rounds):
        for r in runners[k % len(runners):] + runners[:k % len(runners)]:
            for c in range(calls):
                gc.disable()
                try:
                    started = time.perf_counter()
                    r.run()
                    elapsed = time.perf_counter() - started
                finally:
                    gc.enable()
                if c:
                    points[r.name].seconds.append(elapsed)


def sweep(runners, rtols, reps, x_ref, q_rows, log) -> tuple[dict, dict]:
    """Work-precision sweep. Per tolerance: prepare every runner (jit compiles there), one
    untimed run for accuracy and counters (also a warm-up), then ``reps`` timed rounds with the
    methods interleaved (:func:`time_interleaved`).

    Returns ``{method: [Point]}`` and ``{method: [prepare seconds]}``.
    """
    points = {r.name: [] for r in runners}
    prepare = {r.name: [] for r in runners}
    for rtol in rtols:
        live = []
        for r in runners:
            pt = Point(rtol)
            points[r.name].append(pt)
            try:
                prepare[r.name].append(r.prepare(rtol, ATOL_PER_RTOL * rtol))
                pt.error = angle_error(r.run(count=True), x_ref, q_rows)
                pt.counts = r.counts()
                live.append(r)
            except (RuntimeError, emdyn.SimulationError) as exc:
                pt.failure = str(exc).splitlines()[0][:120]
        time_interleaved(live, {r.name: points[r.name][-1] for r in live}, reps)
        log(f"  rtol {rtol:.3g}: " + "; ".join(f"{r.name} {points[r.name][-1].median * 1e3:.2f} ms" for r in live))
    return points, prepare


def reference(sim, forms, problem, q_rows) -> tuple[np.ndarray, float]:
    """emdyn at RTOL_REF and its difference to IDAS (jit) at the same tolerance [rad]."""
    runner = EmdynRunner(sim, problem)
    runner.prepare(RTOL_REF, ATOL_PER_RTOL * RTOL_REF)
    x_ref = runner.run()
    idas = peers.SundialsRunner(forms, problem, "idas", jit=True)
    idas.prepare(RTOL_REF, ATOL_PER_RTOL * RTOL_REF)
    return x_ref, angle_error(idas.run(), x_ref, q_rows)


def compile_times(model, reps) -> dict:
    """Cold compiles into empty cache folders, then cache hits in the same process."""
    cold, runtime_s, model_s, hits = [], [], [], []
    for _ in range(reps):
        with tempfile.TemporaryDirectory(prefix="emdyn-bench-cache-") as cache:
            started = time.perf_counter()
            sim = emdyn.compile(model, cache_dir=cache)
            cold.append(time.perf_counter() - started)
            assert not sim.build.cache_hit and not sim.runtime.cache_hit, "cache folder was not empty"
            runtime_s.append(sim.runtime.compile_seconds)
            model_s.append(sim.build.compile_seconds)
            for _ in range(CACHE_HIT_REPS):
                started = time.perf_counter()
                again = emdyn.compile(model, cache_dir=cache)
                hits.append(time.perf_counter() - started)
                assert again.build.cache_hit and again.runtime.cache_hit
    return {"cold": statistics.median(cold), "runtime": statistics.median(runtime_s),
            "model": statistics.median(model_s), "hit": statistics.median(hits), "hit_max": max(hits)}


def model_share(sim, problem, reps) -> dict:
    """Share of C integration time inside generated model code, and the plain times.

    Four kinds of run alternate, all at RTOL_HEADLINE: with/without ``measure_time``, on the
    full output grid and with only the two end times as output. emdyn does not step to output
    times, so all four integrate alike (checked by the step count). ``measure_time`` adds two
    clock reads per model call, which inflates the total and (a little) the model share.
    ``simulate()`` returns states; the named outputs are evaluated on the first read of
    ``res.y``, timed here separately ("outputs_<grid>").
    """
    tol = {"rtol": RTOL_HEADLINE, "atol": ATOL_PER_RTOL * RTOL_HEADLINE}
    grids = {"grid": problem.t_grid, "ends": np.array([0.0, T_END])}
    samples: dict = {}
    steps = set()
    for _ in range(reps):
        for grid_name, t_eval in grids.items():
            for measured in (True, False):
                started = time.perf_counter()
                res = sim.simulate(T_END, t_eval=t_eval, measure_time=measured, **tol)
                wall = time.perf_counter() - started
                steps.add(res.solver.stats["steps"])
                key = f"{grid_name}_{'measured' if measured else 'plain'}"
                samples.setdefault(f"wall_{key}", []).append(wall)
                samples.setdefault(f"total_{key}", []).append(res.solver.total_seconds)
                if not measured:
                    started = time.perf_counter()
                    res.y  # noqa: B018 -- the first read evaluates the outputs
                    samples.setdefault(f"outputs_{grid_name}", []).append(time.perf_counter() - started)
                if measured:
                    samples.setdefault(f"share_{grid_name}", []).append(
                        res.solver.model_seconds / res.solver.total_seconds)
    assert len(steps) == 1, f"output grids changed the integration: steps {steps}"
    return {k: statistics.median(v) for k, v in samples.items()}


def call_overhead(functions, forms, problem) -> dict:
    """Python cost of one CasADi Function call [s]: a scalar identity in the SX virtual
    machine, and the compiled ODE as scipy calls it (numpy x, DM parameters, numpy result)."""
    s = ca.SX.sym("s")
    identity = ca.Function("identity", [s], [s])
    pu = ca.DM(forms.parameters(problem, problem.segments[0]))
    x = problem.x0.copy()
    ode = functions["ode"]

    def per_call(fn):
        return min(timeit.repeat(fn, number=CALL_LOOP, repeat=5)) / CALL_LOOP

    return {"identity": per_call(lambda: identity(1.0)), "ode": per_call(lambda: ode(x, pu).full().ravel())}


# -- analysis -----------------------------------------------------------------------------
def point_at(points, rtol) -> Point:
    return next(p for p in points if p.rtol == rtol)


def equal_accuracy(points, target_error) -> Point | None:
    """The loosest tolerance whose error is at most ``target_error``, or None."""
    ok = [p for p in points if p.error is not None and p.seconds and p.error <= target_error]
    return max(ok, key=lambda p: p.rtol) if ok else None


def headline(points) -> tuple[float, dict]:
    """emdyn's error at RTOL_HEADLINE and, per method, the sweep point compared with it."""
    target = point_at(points[EMDYN], RTOL_HEADLINE).error
    chosen = {name: (point_at(pts, RTOL_HEADLINE) if name == EMDYN else equal_accuracy(pts, target))
              for name, pts in points.items()}
    return target, chosen


def time_after_each(runners, targets, reps: int) -> dict:
    """Each of ``targets`` timed right after one call of each runner (itself included: that
    is a second call in a row), ``reps`` rounds. This shows what a method's cold start costs
    it, by predecessor, with the same predecessor for every target.

    Returns ``{predecessor name: {target name: [seconds]}}``.
    """
    seconds = {p.name: {t.name: [] for t in targets} for p in runners}
    for _ in range(reps):
        for p in runners:
            for t in targets:
                p.run()
                gc.disable()
                try:
                    started = time.perf_counter()
                    t.run()
                    seconds[p.name][t.name].append(time.perf_counter() - started)
                finally:
                    gc.enable()
    return seconds


def time_headline(runners, chosen: dict, reps: int, b2b_rounds: int,
                  after_reps: int) -> tuple[dict, dict, dict]:
    """Re-time every method at its headline tolerance, all in the same interleaved rounds, so
    the headline ratios do not mix timings taken minutes apart on a noisy machine; then
    again back to back (:func:`time_back_to_back`), and emdyn and the fastest SUNDIALS
    variant right after each method (:func:`time_after_each`). Returns both {name: Point}
    and the latter's timings."""
    live = [r for r in runners if chosen[r.name] is not None]
    fresh, b2b = {}, {}
    for r in live:
        pt = chosen[r.name]
        r.prepare(pt.rtol, ATOL_PER_RTOL * pt.rtol)
        fresh[r.name] = Point(pt.rtol, pt.error, counts=pt.counts)
        b2b[r.name] = Point(pt.rtol, pt.error, counts=pt.counts)
    time_interleaved(live, fresh, reps)
    time_back_to_back(live, b2b, b2b_rounds, B2B_CALLS)
    fastest = fastest_sundials(fresh)
    targets = [r for r in live if r.name in (EMDYN, fastest)]
    after = time_after_each(live, targets, after_reps) if fastest else {}
    return {name: fresh.get(name) for name in chosen}, {name: b2b.get(name) for name in chosen}, after


def fastest_sundials(points: dict) -> str | None:
    """Name of the SUNDIALS variant with the smallest median in ``points`` (None if none ran)."""
    sundials = {n: p for n, p in points.items() if n.startswith(("IDAS", "CVODES")) and p is not None}
    return min(sundials, key=lambda n: sundials[n].median) if sundials else None


# -- report -------------------------------------------------------------------------------
def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.3f}" if seconds < 0.01 else f"{seconds * 1e3:.1f}"


def _first_line(command) -> str:
    try:
        return subprocess.run(command, capture_output=True, text=True, check=True).stdout.splitlines()[0]
    except (OSError, subprocess.CalledProcessError, IndexError):
        return "unknown"


def emdyn_source() -> str:
    """Which emdyn was measured: the git commit of the imported package's checkout."""
    repo = Path(emdyn.__file__).resolve().parent.parent
    commit = _first_line(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"])
    dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--", "emdyn"],
                           capture_output=True, text=True).stdout.strip()
    return f"emdyn {commit}{' with uncommitted changes in emdyn/' if dirty else ''} (imported from {repo})"


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "cpu": cpu, "gcc": _first_line(["gcc", "--version"]),
            "python": platform.python_version(), "casadi": ca.__version__, "scipy": scipy.__version__,
            "numpy": np.__version__, "emdyn": emdyn_source()}


def render(args, points, chosen, b2b, after, prepare, ref_diff, comp, share, overhead, peer_build, reps,
           headline_reps, b2b_rounds, after_reps, n_outputs) -> str:
    target, _ = headline(points)
    emdyn_pt = chosen[EMDYN]
    m = machine()
    out = [SECTION_START, "## Simulation: robot3 (issue 3)", "",
           "Produced by (do not edit by hand):", "",
           f"    {args.command}", "",
           f"- date: {datetime.date.today().isoformat()}; machine: {m['nproc']} CPUs, {m['cpu']}; `{m['gcc']}`",
           f"- {m['emdyn']}",
           f"- Python {m['python']}, casadi {m['casadi']}, scipy {m['scipy']}, numpy {m['numpy']}",
           f"- task: `specs/robot3.yaml`, 0-{T_END:g} s, {N_INTERVALS + 1} output times; "
           f"atol = {ATOL_PER_RTOL:g}·rtol for every method; medians of {reps} repetitions, methods "
           "interleaved, the garbage collector paused during each timed call (as `timeit` does); the machine is "
           "shared, so read ratios, and the spread (max/min - 1) as noise",
           f"- error: max |q - q_ref| [rad] over the 3 joint angles and the grid; q_ref = emdyn at rtol "
           f"{RTOL_REF:g}, which differs from IDAS at rtol {RTOL_REF:g} by **{ref_diff:.2e} rad**",
           "- peers integrate [0,1], [1,2], [2,3] s separately (re-initialised at each, as emdyn restarts "
           "at the input steps) with u held at the segment midpoint value; IDAS: x' = z, 0 = F(t, x, z), "
           "exact Jacobian, `suppress_algebraic`; CVODES and scipy: x' = -(dF/dx')^-1 F(t, x, 0) "
           "(`casadi.solve` on SX) with its exact Jacobian. \"SX VM\": CasADi's interpreter; \"jit C\": "
           f"the integrator's `jit` option (gcc `{' '.join(peers.PEER_JIT_FLAGS)}`, emdyn's flags, see "
           "[compile_flags.md](compile_flags.md)); scipy calls the compiled ODE and Jacobian through "
           "`casadi.external`",
           "- times are wall times of the Python call, the same for every method; each returns the states "
           f"at the grid times (emdyn evaluates its {n_outputs} named outputs when they are first read: "
           "timed separately below, not in these times)", "",
           f"### Headline: equal accuracy (error ≤ emdyn's at rtol {RTOL_HEADLINE:g}: {target:.2e} rad)", "",
           "Each peer at the loosest swept rtol that reaches emdyn's error, all methods re-timed together "
           f"after the sweep, twice: **interleaved**, {headline_reps} rounds of one call per method, each round "
           "in a new random order (each call finds the caches the method before it left), and **back to back**, "
           f"{b2b_rounds} rounds of {B2B_CALLS} calls in a row per method, the first of each block not "
           "recorded (as `timeit` repeats a statement, and as a sweep or an optimisation calls a simulator).", "",
           "| method | rtol | error [rad] | interleaved [ms] | / emdyn | spread | back to back [ms] | / emdyn "
           "| spread | steps | f evals | Jacobian evals |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    emdyn_b2b = b2b[EMDYN]
    for name, pt in chosen.items():
        if pt is None:
            out.append(f"| {name} | never reached in the sweep | | | | | | | | | | |")
            continue
        c, pb = pt.counts, b2b[name]
        out.append(f"| {name} | {pt.rtol:.3g} | {pt.error:.2e} | {_ms(pt.median)} | "
                   f"{pt.median / emdyn_pt.median:.1f}x | {pt.spread:.0%} | {_ms(pb.median)} | "
                   f"{pb.median / emdyn_b2b.median:.1f}x | {pb.spread:.0%} | {c['steps']} | {c['f_evals']} | "
                   f"{c['jac_evals']} |")
    out += ["", "f evals: residual (emdyn, IDAS) or right-hand side (CVODES, scipy) evaluations; Jacobian evals: "
            "emdyn's Newton-matrix evaluations, SUNDIALS' Jacobian calls, scipy's `njev`. Steps of the peers are "
            "summed over the three segments.", ""]
    out += render_after_each(after, after_reps)
    out += render_targets(points, chosen, b2b, comp, share)
    out += render_emdyn_details(comp, share, emdyn_pt, overhead, prepare, peer_build)
    out += render_sweep(points)
    out.append(SECTION_END)
    return "\n".join(out) + "\n"


def render_after_each(after: dict, after_reps: int) -> list:
    """The table of :func:`time_after_each`: medians and the ratio, by predecessor."""
    if not after:
        return []
    fastest = next(n for n in next(iter(after.values())) if n != EMDYN)
    out = ["### Right after each method", "",
           f"emdyn and the fastest SUNDIALS variant ({fastest}), each timed right after one call of the "
           f"method in the first column ({after_reps} rounds, medians): what a cold start costs each, with the "
           "same predecessor for both. The first row is a second call in a row.", "",
           f"| called right after | emdyn [ms] | {fastest} [ms] | ratio |", "|---|---:|---:|---:|"]
    rows = sorted(after.items(), key=lambda kv: kv[0] != EMDYN)  # emdyn's own row first
    for pred, by_target in rows:
        e, f = statistics.median(by_target[EMDYN]), statistics.median(by_target[fastest])
        out.append(f"| {pred} | {_ms(e)} | {_ms(f)} | {f / e:.1f}x |")
    return out + [""]


def render_targets(points, chosen, b2b, comp, share) -> list:
    emdyn_t = chosen[EMDYN].median
    sundials = {n: p for n, p in chosen.items() if n.startswith(("IDAS", "CVODES")) and p is not None}
    fastest = fastest_sundials(chosen)
    bdf = chosen.get(SCIPY_BDF)
    emdyn_b2b = b2b[EMDYN].median

    def row(what, measured, met):
        return f"| {what} | {measured} | {'yes' if met else '**no**'} |"

    out = ["### Targets of the issue", "", "| target | measured | met |", "|---|---|---|"]
    if fastest:
        # met only if met both ways; the fastest peer of each timing
        ratio = sundials[fastest].median / emdyn_t
        fastest_b2b = min(sundials, key=lambda n: b2b[n].median)
        ratio_b2b = b2b[fastest_b2b].median / emdyn_b2b
        out.append(row(f"≥ {TARGET_SUNDIALS_SPEEDUP:g}x faster than the fastest SUNDIALS variant",
                       f"{ratio:.1f}x interleaved ({fastest}); {ratio_b2b:.1f}x back to back ({fastest_b2b})",
                       min(ratio, ratio_b2b) >= TARGET_SUNDIALS_SPEEDUP))
    else:
        out.append("| ≥ 5x faster than the fastest SUNDIALS variant | no SUNDIALS variant reached the error | - |")
    if bdf is not None:
        ratio = bdf.median / emdyn_t
        ratio_b2b = b2b[SCIPY_BDF].median / emdyn_b2b
        out.append(row(f"≥ {TARGET_SCIPY_BDF_SPEEDUP:g}x faster than scipy BDF",
                       f"{ratio:.0f}x interleaved; {ratio_b2b:.0f}x back to back",
                       min(ratio, ratio_b2b) >= TARGET_SCIPY_BDF_SPEEDUP))
    else:
        out.append("| ≥ 100x faster than scipy BDF | scipy BDF never reached the error | - |")
    out.append(row(f"≥ {TARGET_MODEL_SHARE:.0%} of run time inside generated code",
                   f"{share['share_grid']:.0%} of the C integration on the {N_INTERVALS + 1}-point grid "
                   f"(`model_seconds / total_seconds`, dense output included); {share['share_ends']:.0%} with only "
                   "the two end times as output", share["share_grid"] >= TARGET_MODEL_SHARE))
    out.append(row(f"robot3 compile < {TARGET_COMPILE_SECONDS:g} s",
                   f"{comp['model']:.2f} s model library (+ {comp['runtime']:.2f} s runtime library, once "
                   f"per emdyn version; {comp['cold']:.2f} s cold `compile()` in all)",
                   comp["model"] < TARGET_COMPILE_SECONDS))
    out.append(row(f"cache hit < {TARGET_CACHE_HIT_SECONDS * 1e3:g} ms", f"{comp['hit'] * 1e3:.1f} ms",
                   comp["hit"] < TARGET_CACHE_HIT_SECONDS))
    return out + [""]


def render_emdyn_details(comp, share, emdyn_pt, overhead, prepare, peer_build) -> list:
    c_median = statistics.median(emdyn_pt.c_seconds) if emdyn_pt.c_seconds else None
    jit = {n: statistics.median(v) for n, v in prepare.items() if "jit" in n and v}
    out = ["### emdyn: where the time goes", "",
           "| quantity | value |", "|---|---:|",
           f"| cold `emdyn.compile(model)` into an empty cache (median) | {comp['cold']:.2f} s |",
           f"| of which runtime library (`sim.runtime.compile_seconds`) | {comp['runtime']:.2f} s |",
           f"| of which model library (`sim.build.compile_seconds`) | {comp['model']:.2f} s |",
           f"| cache hit, `emdyn.compile(model)` again (median / max of {CACHE_HIT_REPS}·reps) | "
           f"{comp['hit'] * 1e3:.1f} / {comp['hit_max'] * 1e3:.1f} ms |",
           f"| `simulate()` wall time (alone, not interleaved), rtol {RTOL_HEADLINE:g}, {N_INTERVALS + 1} output "
           "times, no `measure_time` | "
           f"{_ms(share['wall_grid_plain'])} ms |",
           f"| C integration (`res.solver.total_seconds`), no `measure_time` | {_ms(share['total_grid_plain'])} ms |",
           f"| rest of the wall time (Python, ctypes, Result) | "
           f"{_ms(share['wall_grid_plain'] - share['total_grid_plain'])} ms |",
           f"| first read of the {N_INTERVALS + 1} x 45 named outputs (`res.y`, one C call) | "
           f"{_ms(share['outputs_grid'])} ms |",
           f"| the same run with only t = 0 and {T_END:g} s as output times: wall / C integration | "
           f"{_ms(share['wall_ends_plain'])} / {_ms(share['total_ends_plain'])} ms |",
           f"| C integration with `measure_time=True` ({N_INTERVALS + 1} / 2 output times) | "
           f"{_ms(share['total_grid_measured'])} / {_ms(share['total_ends_measured'])} ms |",
           f"| **share inside generated model code during the integration** (2 output times) | "
           f"**{share['share_ends']:.0%}** |",
           f"| `model_seconds / total_seconds` with {N_INTERVALS + 1} output times | {share['share_grid']:.0%} |"]
    if c_median is not None:
        out.append(f"| C integration during the headline timings | {_ms(c_median)} ms |")
    out += [f"| Python call of a CasADi Function: scalar identity (SX VM) | {overhead['identity'] * 1e6:.1f} µs |",
            f"| Python call of the compiled ODE as scipy makes it | {overhead['ode'] * 1e6:.1f} µs |",
            f"| peers: symbolic explicit ODE + Jacobian (`casadi.solve` on SX) | {peer_build['forms'] * 1e3:.1f} ms |",
            f"| peers: codegen + gcc of the scipy ODE library | {peer_build['scipy_lib']:.2f} s |"]
    out += [f"| {n}: integrator build incl. jit compile, per tolerance (median) | {s:.2f} s |" for n, s in jit.items()]
    return out + [""]


def render_sweep(points) -> list:
    out = ["### Work-precision sweep", "",
           "Error vs time for every method (time: median wall time; '-': the run failed).", "",
           "| method | rtol | error [rad] | time [ms] | spread | steps | f evals | Jacobian evals |",
           "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, pts in points.items():
        for pt in pts:
            if pt.error is None:
                out.append(f"| {name} | {pt.rtol:.3g} | - | - | | | | {pt.failure} |")
                continue
            c = pt.counts
            out.append(f"| {name} | {pt.rtol:.3g} | {pt.error:.2e} | {_ms(pt.median)} | {pt.spread:.0%} | "
                       f"{c['steps']} | {c['f_evals']} | {c['jac_evals']} |")
    return out + [""]


def write_section(path: Path, section: str) -> None:
    """Replace the marked section of ``path`` (or append it; create the file if missing)."""
    if path.exists():
        text = path.read_text()
    else:
        text = ("# Benchmarks\n\nResults of the scripts in this folder; each writes its own marked section. "
                "Compile flags of the generated code: [compile_flags.md](compile_flags.md).\n\n")
    start, end = text.find(SECTION_START), text.find(SECTION_END)
    if start >= 0 and end > start:
        text = text[:start] + section + text[end + len(SECTION_END):].lstrip("\n")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


# -- main -------------------------------------------------------------------------------------
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: fewer repetitions and tolerances")
    parser.add_argument("--no-write", action="store_true", help="print the README section instead of writing it")
    args = parser.parse_args(argv)
    env = f"PYTHONPATH={shlex.quote(os.environ['PYTHONPATH'])} " if os.environ.get("PYTHONPATH") else ""
    args.command = env + "python benchmarks/bench_simulate.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv))
    rtols = SWEEP_QUICK if args.quick else SWEEP_FULL
    reps = REPS_QUICK if args.quick else REPS_FULL

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    model = emdyn.load(SPEC)
    log("compile times ...")
    comp = compile_times(model, COMPILE_REPS_QUICK if args.quick else COMPILE_REPS_FULL)
    bench_cache = tempfile.TemporaryDirectory(prefix="emdyn-bench-cache-")  # private: no shared-cache races
    sim = emdyn.compile(model, cache_dir=bench_cache.name)
    problem = peers.make_problem(model, T_END, N_INTERVALS)
    q_rows = [k for k, s in enumerate(model.states) if s.kind == "q"]
    forms = peers.CasadiForms(model, problem)
    with peers.scratch_dir() as scratch:
        functions, lib_seconds = peers.compile_ode_library(forms, scratch)
        log("reference ...")
        x_ref, ref_diff = reference(sim, forms, problem, q_rows)
        runners = [EmdynRunner(sim, problem),
                   *(peers.SundialsRunner(forms, problem, plugin, jit) for plugin in ("idas", "cvodes")
                     for jit in (False, True)),
                   *(peers.ScipyRunner(functions, forms, problem, method) for method in ("BDF", "Radau"))]
        log("sweep ...")
        points, prepare = sweep(runners, rtols, reps, x_ref, q_rows, log)
        log("headline ...")
        headline_reps = HEADLINE_REPS_QUICK if args.quick else HEADLINE_REPS_FULL
        b2b_rounds = B2B_ROUNDS_QUICK if args.quick else B2B_ROUNDS_FULL
        after_reps = AFTER_REPS_QUICK if args.quick else AFTER_REPS_FULL
        chosen, b2b, after = time_headline(runners, headline(points)[1], headline_reps, b2b_rounds, after_reps)
        log("model share, call overhead ...")
        share = model_share(sim, problem, max(reps, 5))
        overhead = call_overhead(functions, forms, problem)
    section = render(args, points, chosen, b2b, after, prepare, ref_diff, comp, share, overhead,
                     {"forms": forms.build_seconds, "scipy_lib": lib_seconds}, reps, headline_reps, b2b_rounds,
                     after_reps, len(model.output_names))
    if args.no_write:
        print(section)
    else:
        write_section(README, section)
        log(f"wrote {README.relative_to(ROOT)}")
        print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
