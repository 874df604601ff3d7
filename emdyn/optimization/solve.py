"""Solve a task with IPOPT and return the :class:`Plan`: optimized inputs and trajectory.

Choices:

- **Exact Hessian** of the Lagrangian (CasADi AD through the mapped per-interval SX
  function). The NLP is sparse and small-banded, so the exact Hessian costs little more
  than the Jacobian and gives IPOPT's Newton steps their quadratic convergence; quasi-
  Newton (``solver: {hessian: limited-memory}``) is available but needs many more
  iterations on these stiff, strongly coupled constraints.
- **Warm start** from a simulation of the spec's own inputs with the C integrator, sampled
  at every collocation point, so that the first iterate satisfies the dynamics and only
  the boundary conditions and limits are violated. A simulation that fails part way
  keeps its last state for the rest of the horizon.
- **Continuation in Coulomb friction** (``solver: {continuation: friction}``, the default
  when a motor has static friction). The model's friction ``tau_c tanh(N q' / w_s)``
  changes sign within ~0.005 rad/s of joint speed (w_s = 1 rad/s at the motor, gear 199):
  a step on the collocation grid. Solved directly, IPOPT wanders between local optima
  that differ in how the joints pass through that band, with many iterations and an
  objective that depends on the options. The problem is first solved without static
  friction (smooth, and quick to solve), then re-solved with the nominal model from that
  point (benchmarks/README.md, "Design measurements: Friction continuation"). Only the
  last stage's model is the spec's; the verification uses it.
- **Grid refinement** (``solver: {refine: 3}`` passes): intervals where a motor's friction
  switches sign are split and the problem re-solved from the interpolated solution
  (:func:`~emdyn.optimization.transcription.refine_grid`).
- **Back-off of limits** overshot between collocation points: collocation imposes a
  limit only at its points, and an active one is overshot between them in the C
  re-simulation, within the current loop's transients, which no practical grid resolves
  (benchmarks/README.md, "Design measurements: Limit back-off"). When an active limit's
  overshoot exceeds the verification's tolerance
  (:data:`~emdyn.optimization.verify.BOUND_OVERSHOOT`) but not ``BACKOFF_MAX_OVERSHOOT``
  (more means a grid too coarse), the NLP's limit is tightened by ``BACKOFF_SAFETY``
  times the overshoot and the problem re-solved warm, while the overshoot shrinks, at
  most ``BACKOFF_PASSES`` times (:func:`back_off_limits`); the task's own limits are what
  the verification checks.
- IPOPT's own gradient-based scaling; tolerances from the task.

Failures raise :class:`~emdyn.errors.OptimizationError` with attributes ``status``
(IPOPT's return status), ``report`` (:class:`SolveReport`) and ``iterate`` (the
:class:`Plan` IPOPT stopped at, its best point in the end).
"""

from __future__ import annotations

import csv
import dataclasses
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from emdyn.electrical import signals as sig
from emdyn.errors import CompileError, OptimizationError, SimulationError
from emdyn.files import replace_atomically, write_text
from emdyn.optimization.task import Task, load_task
from emdyn.optimization.transcription import Collocation, interpolate_solution, refine_grid
from emdyn.optimization.verify import verify
from emdyn.sim import compile

#: IPOPT statuses accepted as a solution (the second: within IPOPT's acceptable tolerances).
SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
INFEASIBLE = ("Infeasible_Problem_Detected",)
#: A failed solve whose iterate violates constraints by more than this [SI] found no
#: feasible point at all, which the message says.
FEASIBLE_VIOLATION = 1e-6
#: Barrier parameter and bound push of warm re-solves.
WARM_MU = 1e-4
WARM_PUSH = 1e-6
#: Relative tolerance of the warm-start simulation (sampled at every collocation point;
#: it only seeds IPOPT, so its accuracy is not critical).
WARM_START_RTOL = 1e-5
#: Limit back-off. A pass tightens a limit by BACKOFF_SAFETY times its relative overshoot:
#: the overshoot of a limit the optimizer rides scales with the limit, so 1x would just
#: reach it, and the half more covers its change with the re-solved motion
#: (benchmarks/README.md, "Design measurements: Limit back-off").
#: Three passes at most: a limit still overshot after two is not converging.
BACKOFF_PASSES = 3
BACKOFF_SAFETY = 1.5
#: Largest relative overshoot backed off: more means a grid too coarse for the motion
#: (refine it), not a lag between points; and 1.5x of it keeps every factor above 0.9.
BACKOFF_MAX_OVERSHOOT = 0.05
#: A limit counts as active when the optimizer comes within this fraction of it.
BACKOFF_ACTIVE = 0.99


@dataclass(frozen=True)
class SolveReport:
    """What IPOPT did.

    Attributes
    ----------
    status : str
        IPOPT return status (``Solve_Succeeded``...).
    success : bool
    iterations : int
    objective : float
        Objective at the returned point (SI: J, V^2 s, s...).
    constraint_violation : float
        Largest violation of any constraint or bound at the returned point [SI].
    build_seconds, warm_start_seconds, solve_seconds : float
        Wall times: NLP construction, warm-start simulation, IPOPT.
    n_variables, n_constraints : int
    stage_iterations : tuple of int
        Iterations of each IPOPT run: continuation stages, refined grids, back-off.
    intervals : int
        Collocation intervals of the final grid.
    refinements : int
        Grid refinement passes done (:func:`~emdyn.optimization.transcription.refine_grid`).
    backoff : tuple of (str, float)
        Limits the NLP imposed tightened, as (signal, factor on the task's limit), after
        the C re-simulation overshot them between collocation points.
    backoff_note : str
        Why the back-off stopped before the limits held (a failed re-solve), or "".
    """

    status: str
    success: bool
    iterations: int
    objective: float
    constraint_violation: float
    build_seconds: float
    warm_start_seconds: float
    solve_seconds: float
    n_variables: int
    n_constraints: int
    stage_iterations: tuple = ()
    intervals: int = 0
    refinements: int = 0
    backoff: tuple = ()  # ((signal, factor), ...): limits tightened in the NLP
    backoff_note: str = ""  # why the back-off stopped early, if it did

    def __str__(self) -> str:
        stages = f" ({' + '.join(map(str, self.stage_iterations))})" if len(self.stage_iterations) > 1 else ""
        return (f"IPOPT {self.status}: {self.iterations} iterations{stages}, objective {self.objective:.6g}, "
                f"constraint violation {self.constraint_violation:.2e}, solve {self.solve_seconds:.2f} s "
                f"(build {self.build_seconds:.2f} s, warm start {self.warm_start_seconds:.2f} s; {self.intervals} "
                f"intervals after {self.refinements} refinements, {self.n_variables} variables, "
                f"{self.n_constraints} constraints"
                + "".join(f"; {sig} limit backed off to {f:.4g}x" for sig, f in self.backoff)
                + (f"; {self.backoff_note}" if self.backoff_note else "") + ")")


@dataclass(frozen=True)
class Plan:
    """Optimized driver inputs and the optimizer's trajectory.

    Attributes
    ----------
    task : Task
    T : float
        Horizon [s] (optimized when free).
    t : ndarray
        State times [s]: 0 and every collocation point.
    x : ndarray (len(t), nx)
        States at ``t``, columns ``state_names``.
    y : ndarray (len(t) - 1, ny)
        Model outputs at the collocation points ``t[1:]``, columns ``output_names``.
    input_times : ndarray
        Times [s] of the input nodes.
    inputs : dict motor -> ndarray
        Optimized V_in [V] at ``input_times`` for each free motor.
    report : SolveReport
    """

    task: Task
    T: float
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    input_times: np.ndarray
    inputs: dict
    report: SolveReport
    collocation: Collocation = field(repr=False, compare=False, default=None)
    #: ``(rtol, atol, Verification)`` of the last re-simulation (the back-off's, reused by
    #: :meth:`verify`: the same simulations are not run twice).
    _checked: tuple = field(repr=False, compare=False, default=None)

    @property
    def model(self):
        return self.task.model

    @property
    def state_names(self):
        return self.model.state_names

    @property
    def output_names(self):
        return self.model.output_names

    def __getitem__(self, name):
        """``plan["m1.i"]``: a state over :attr:`t` or an output over ``t[1:]``."""
        if name in self.state_names:
            return self.x[:, self.state_names.index(name)]
        if name in self.output_names:
            return self.y[:, self.output_names.index(name)]
        raise KeyError(f"unknown signal '{name}'")

    def series(self, name):
        """``(times, values)`` of a state (over :attr:`t`) or output (over ``t[1:]``)."""
        return (self.t if name in self.state_names else self.t[1:]), self[name]

    @property
    def interpolation(self) -> str:
        """Table interpolation of the inputs: ``linear`` or ``hold``."""
        return "linear" if self.task.parameterization == "piecewise_linear" else "hold"

    def input_signals(self) -> dict:
        """``{motor: TableSignal}`` of the optimized V_in [V], for ``simulate(inputs=...)``."""
        return {m: sig.TableSignal(tuple(self.input_times), tuple(v), self.interpolation)
                for m, v in self.inputs.items()}

    def all_inputs(self, t) -> np.ndarray:
        """Every motor's V_in [V] at times ``t`` (free: optimized; others: the spec's)."""
        t = np.asarray(t, dtype=float)
        free = self.input_signals()
        cols = []
        for info, m in zip(self.model.inputs, self.model.spec.motors):
            s = free.get(m.name, info.signal)
            cols.append(np.asarray(s.value(t), dtype=float) * np.ones_like(t))
        return np.column_stack(cols)

    def write_inputs(self, folder) -> dict:
        """Write each optimized input as ``<motor>_vin.csv`` (t [s], V_in [V]) and a spec
        snippet ``inputs.yaml`` using them; returns {name: path}."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        written = {}
        lines = [f"# Optimized driver inputs of task '{self.task.name}' (T = {self.T:.6g} s): paste under",
                 f"# `motors:` of {self.task.spec_path.name}; V_in is in volts, so `command: voltage`.",
                 "motors:"]
        for m, values in self.inputs.items():
            path = folder / f"{m}_vin.csv"
            with replace_atomically(path) as fh:
                out = csv.writer(fh)
                out.writerow(["t", f"{m}.vin"])
                for t, v in zip(self.input_times, values):
                    out.writerow([repr(float(t)), repr(float(v))])
            written[m] = path
            lines += [f"  {m}:", "    command: voltage",
                      f"    input: {{type: table, csv: {path.name}, interpolation: {self.interpolation}}}"]
        snippet = folder / "inputs.yaml"
        write_text(snippet, "\n".join(lines) + "\n")
        written["snippet"] = snippet
        return written

    def verify(self, **kwargs):
        """Re-simulate the optimized inputs with the C BDF integrator and compare
        (see :func:`emdyn.optimization.verify.verify`)."""
        return verify(self, **kwargs)


def optimize(task, *, params=None) -> Plan:
    """Design the driver input voltages of a task.

    Parameters
    ----------
    task : str, Path or Task
        A task file (``format: emdyn-task/1``) or a loaded :class:`Task`.
    params : dict, optional
        Parameter overrides ``{name: SI value}`` of the model.

    Returns
    -------
    Plan

    Raises
    ------
    SpecError
        The task or its spec is invalid.
    OptimizationError
        IPOPT found no solution (``infeasible`` in the message when it converged to a
        point of locally least constraint violation, IPOPT's "Infeasible_Problem_Detected");
        ``.iterate`` holds the point it stopped at.
    """
    if not isinstance(task, Task):
        task = load_task(task)
    model = task.model
    p = model.parameter_vector(params)
    build_s = warm_s = solve_s = 0.0
    iters, fractions, prev = [], None, None
    for refinement in range(task.solver.refine + 1):
        t_build = time.perf_counter()
        col = Collocation(task, p, fractions)
        lbx, ubx, lbg, ubg = col.bounds()
        warm = None
        build_s += time.perf_counter() - t_build
        if prev is None:
            t_ws = time.perf_counter()
            w = warm_start(col, p) if task.solver.warm_start == "simulation" else _zero_start(col, lbx, ubx)
            warm_s = time.perf_counter() - t_ws
            stages = continuation_stages(task, model, p)
            lam = {}
        else:  # a refined grid starts from the previous solution, with the spec's own model
            w = interpolate_solution(prev[0], prev[1], col)
            stages, lam = [p], {}
        for n, stage_p in enumerate(stages):
            t_build = time.perf_counter()
            if prev is None and n == 0:
                solver = _Solver(col, task.solver, warm=False)
            else:
                solver = warm = warm or _Solver(col, task.solver, warm=True)
            build_s += time.perf_counter() - t_build
            t_solve = time.perf_counter()
            sol = solver(x0=w, p=stage_p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **lam)
            solve_s += time.perf_counter() - t_solve
            stats = solver.stats()
            w = np.array(sol["x"]).ravel()
            lam = {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}
            iters.append(int(stats.get("iter_count", -1)))
            status = str(stats.get("return_status", "unknown"))
            if status not in SUCCESS:
                failed_stage = (n, len(stages), stage_p)
                break
        if status not in SUCCESS or refinement == task.solver.refine:
            break
        fractions = refine_grid(col, col.unpack(w)[1], p)
        if fractions is None:
            break
        prev = (col, w)
    times = {"build": build_s, "warm_start": warm_s, "solve": solve_s}
    if status not in SUCCESS:
        # the violation and the iterate are those of the problem IPOPT stopped in (the
        # frictionless first stage: the nominal model's friction would show as a violation)
        n, n_stages, stage_p = failed_stage
        stage = f"stage {n + 1} of {n_stages}, {STAGE_NAMES[n]}" if n_stages == len(STAGE_NAMES) else ""
        plan = make_plan(col, w, _report(col, sol, w, status, iters, times, refinement, p=stage_p), p=stage_p)
        raise _failure(task, plan.report, plan, stage)
    plan = make_plan(col, w, _report(col, sol, w, status, iters, times, refinement))
    return back_off_limits(plan, col, lambda: warm or _Solver(col, task.solver, warm=True), w, p, lam, iters, times,
                           refinement)


def _report(col, sol, w, status, iters, times, refinement, margins=(), note="", p=None) -> SolveReport:
    return SolveReport(status=status, success=status in SUCCESS, iterations=sum(iters), objective=float(sol["f"]),
                       constraint_violation=col.violation(w, p), build_seconds=times["build"],
                       warm_start_seconds=times["warm_start"], solve_seconds=times["solve"], n_variables=col.n_w,
                       n_constraints=col.n_constraints, stage_iterations=tuple(iters), intervals=col.N,
                       refinements=refinement, backoff=tuple(margins), backoff_note=note)


def back_off_limits(plan, col, make_solver, w, p, lam, iters, times, refinement) -> Plan:
    """Tighten the NLP's limits that the C re-simulation overshoots between collocation
    points, and re-solve warm (see the module's docstring), at most ``BACKOFF_PASSES``
    times. Only an active limit (the optimizer at it) overshot by at most
    ``BACKOFF_MAX_OVERSHOOT`` is backed off, and only while its overshoot shrinks; larger
    ones mean a grid too coarse for the motion, which the verification reports. A failed
    re-solve keeps the last solution and says so in its report."""
    margins, previous = {}, {}
    solver = None
    for n in range(BACKOFF_PASSES):
        over = {s: e for s, e in overshot_limits(plan, col, margins).items()
                if e <= BACKOFF_MAX_OVERSHOOT and e < previous.get(s, np.inf)}
        if not over:
            break
        trial = dict(margins)
        for signal, excess in over.items():
            trial[signal] = trial.get(signal, 1.0) * (1.0 - BACKOFF_SAFETY * excess)
        lbx, ubx, lbg, ubg = col.bounds(trial)
        solver = solver or make_solver()
        started = time.perf_counter()
        sol = solver(x0=w, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **lam)
        times["solve"] += time.perf_counter() - started
        stats = solver.stats()
        iters.append(int(stats.get("iter_count", -1)))
        status = str(stats.get("return_status", "unknown"))
        if status not in SUCCESS:  # keep the last solution: its verification tells the overshoot
            note = (f"back-off pass {n + 1} ({', '.join(f'{s} at {f:.4g}x' for s, f in sorted(trial.items()))}) "
                    f"ended in {status}; kept the solution before it")
            old = plan.report
            report = dataclasses.replace(old, iterations=sum(iters), stage_iterations=tuple(iters),
                                         solve_seconds=times["solve"], backoff_note=note)
            return dataclasses.replace(plan, report=report)
        previous, margins = over, trial
        w = np.array(sol["x"]).ravel()
        lam = {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}
        plan = make_plan(col, w, _report(col, sol, w, status, iters, times, refinement, sorted(margins.items())))
    return plan


def overshot_limits(plan, col, margins) -> dict:
    """``{signal: relative overshoot}`` of the active limits the NLP can tighten that the
    C re-simulation overshoots beyond the verification's tolerance. ``margins``: the
    factors already applied (a limit is active when the optimizer is within
    ``BACKOFF_ACTIVE`` of the NLP's tightened value). A re-simulation that fails gives
    none: the verification then reports why."""
    adjustable = col.adjustable_limits()
    try:
        checks = verify(plan).bounds
    except (SimulationError, CompileError):
        return {}
    # (a limit broken at the collocation points themselves is IPOPT's to report, not ours to tighten)
    return {b.signal: b.overshoot for b in checks
            if b.signal in adjustable and not b.ok and b.held_at_points
            and b.collocation_max >= BACKOFF_ACTIVE * b.limit * margins.get(b.signal, 1.0)}


#: What the stages of :func:`continuation_stages` solve, for messages.
STAGE_NAMES = ("static friction off", "the spec's model")


def continuation_stages(task, model, p) -> list:
    """Parameter vectors to solve with in turn; the last is always ``p`` itself."""
    names = model.parameters.names
    idx = [names.index(f"motors.{m.name}.static_friction") for m in model.spec.motors]
    if task.solver.continuation != "friction" or not any(p[i] > 0 for i in idx):
        return [p]
    smooth = np.array(p, dtype=float)
    smooth[idx] = 0.0
    return [smooth, p]


class _Solver:
    """The IPOPT nlpsol of a collocation (cold, or warm-started: see solver_options)."""

    def __init__(self, col, options, warm):
        # a CasADi name is an identifier; a task's name (its file's stem) need not be one
        name = "emdyn_" + re.sub(r"\W", "_", col.task.name, flags=re.ASCII)
        self.fn = ca.nlpsol(name, "ipopt", col.nlp, solver_options(options, warm=warm))

    def __call__(self, **kw):
        return self.fn(**kw)

    def stats(self):
        return self.fn.stats()


def solver_options(options, warm=False) -> dict:
    """nlpsol options of IPOPT from the task's solver section.

    ``warm``: a re-solve from a nearby solution (continuation stage, refined grid, limit
    back-off): start with a small barrier parameter and the given multipliers, so IPOPT
    stays at the local optimum it was handed instead of re-centring and wandering off to
    another.
    """
    extra = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": WARM_MU,
             "ipopt.warm_start_bound_push": WARM_PUSH, "ipopt.warm_start_mult_bound_push": WARM_PUSH} \
        if warm else {}
    return {**extra,
        "ipopt.max_iter": options.max_iter,
        "ipopt.tol": options.tol,
        "ipopt.print_level": options.print_level,
        "ipopt.hessian_approximation": options.hessian,
        "ipopt.sb": "yes",
        "print_time": False,
        # The MX graph over the mapped SX interval function: expanding it to one SX graph
        # evaluates faster but takes seconds to build per grid, and time and memory per
        # interval grow with the model (a large one sets solver: {expand: false})
        # (benchmarks/README.md, "Design measurements: NLP expansion")
        "expand": options.expand,
    }


def warm_start(col: Collocation, p) -> np.ndarray:
    """Decision vector from a C simulation of the spec's own inputs over the (guessed) T."""
    model, task = col.model, col.task
    T = task.horizon.T
    times = col.unit_times() * T
    sim = compile(model)
    try:
        res = sim.simulate(T, t_eval=times, rtol=WARM_START_RTOL, params=dict(zip(model.parameters.names, p)))
        X = res.x
    except SimulationError as exc:
        part = exc.result.x if exc.result is not None and len(exc.result.t) else model.default_x0()[None, :]
        X = np.vstack([part, np.repeat(part[-1:], len(times) - len(part), axis=0)])
    U = np.array([[model.inputs[i].signal.value(t) for t in col.input_unit_times() * T] for i in col.free])
    return col.pack(X.T, U.reshape(col.nf, col.n_nodes), T)


def _zero_start(col, lbx, ubx):
    """Initial state held over the horizon, zero inputs (``warm_start: none``)."""
    T = col.task.horizon.T
    x0 = np.where(np.isfinite(lbx[:col.nx]), lbx[:col.nx], 0.0)
    X = np.repeat(x0[:, None], col.n_points + 1, axis=1)
    return col.pack(X, np.zeros((col.nf, col.n_nodes)), T)


def make_plan(col: Collocation, w, report, p=None) -> Plan:
    """Plan of a decision vector: times, states, outputs at collocation points (with the
    parameters ``p``, default the collocation's), inputs."""
    model = col.model
    T, X, Xd, U = col.unpack(w)
    t = col.unit_times() * T
    u_times = col.input_unit_times() * T
    inputs = {col.motor_names[i]: U[k].copy() for k, i in enumerate(col.free)}
    plan = Plan(col.task, T, t, X.T.copy(), np.zeros((0, len(model.output_names))), u_times, inputs, report, col)
    u_all = _inputs_at_points(plan, col)
    p = col.p if p is None else p
    y = np.array([np.array(model.outputs(tk, X[:, k + 1], Xd[:, k], p, u_all[k])).ravel()
                  for k, tk in enumerate(t[1:])])
    object.__setattr__(plan, "y", y)
    return plan


def _inputs_at_points(plan, col):
    """Inputs at the collocation points exactly as the NLP saw them (left-continuous
    within each interval for piecewise-constant inputs: a point at an interval's end
    belongs to that interval)."""
    c = col.scheme.points
    N, T, fr = col.N, plan.T, col.fractions
    out = []
    fixed = [i.signal for i in col.model.inputs]
    for k in range(N):
        for cj in c:
            t = (fr[k] + cj * (fr[k + 1] - fr[k])) * T
            u = np.zeros(len(col.motor_names))
            for i in col.free:
                vals = plan.inputs[col.motor_names[i]]
                u[i] = (1 - cj) * vals[k] + cj * vals[k + 1] if col.linear else vals[k]
            for i in col.fixed:
                u[i] = float(fixed[i].value(t))
            out.append(u)
    return np.array(out)


def _failure(task, report, plan, stage="") -> OptimizationError:
    if report.status in INFEASIBLE:
        # IPOPT's verdict is local (it converged to a minimum of the constraint violation),
        # not a proof; almost always the task asks too much
        head = (f"task '{task.name}' looks infeasible: IPOPT found no input that satisfies the dynamics, "
                f"limits and boundary conditions together, and stopped at a point of least violation "
                f"(a horizon too short for the limits, or unreachable final conditions?)")
    elif report.constraint_violation > FEASIBLE_VIOLATION:
        head = (f"task '{task.name}': no feasible point found (likely infeasible: a horizon too short for "
                f"the current and voltage limits, or unreachable final conditions)")
    else:
        head = f"task '{task.name}': IPOPT did not converge"
    where = f" in {stage}" if stage else ""
    exc = OptimizationError(f"{head} (IPOPT status {report.status}{where}; after {report.iterations} iterations "
                            f"the best iterate violates the constraints by {report.constraint_violation:.3g}); "
                            f"the iterate is attached as .iterate")
    exc.status = report.status
    exc.report = report
    exc.iterate = plan
    return exc
