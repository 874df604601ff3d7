"""Optimal input design (emdyn.optimize): the collocation scheme, a closed-form optimum,
infeasibility, task errors, verification by C re-simulation, and the shipped robot3 tasks."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

import emdyn
from emdyn.errors import OptimizationError, SpecError
from emdyn.optimization import is_task_file, load_task, optimize
from emdyn.optimization.transcription import radau_scheme, vibration_energy

from conftest import ROOT, SPECS

DATA = ROOT / "tests" / "data" / "optimize"


# -- the scheme ---------------------------------------------------------------------------
@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_radau_quadrature_and_differentiation_are_exact(degree):
    sch = radau_scheme(degree)
    assert sch.points[-1] == pytest.approx(1.0, abs=1e-14)
    # quadrature exact up to degree 2d - 2 (Radau), not beyond
    for k in range(2 * degree - 1):
        assert sch.weights @ sch.points**k == pytest.approx(1.0 / (k + 1), abs=1e-13)
    if degree > 1:
        k = 2 * degree - 1
        assert abs(sch.weights @ sch.points**k - 1.0 / (k + 1)) > 1e-8
    # the differentiation matrix is exact for polynomials of degree <= d
    nodes = np.concatenate([[0.0], sch.points])
    for k in range(degree + 1):
        np.testing.assert_allclose(nodes**k @ sch.derivative, k * sch.points ** max(k - 1, 0) * (k > 0),
                                   atol=1e-11)


# -- closed form: minimum-effort rest-to-rest of a linear motor ----------------------------
def linear_motor_matrices(model):
    """``x' = A x + B V`` of tests/data/optimize/linear_motor.yaml with x = [q, w]: with
    La = 0 the current is I = (V - Ka w) / Ra (numbers from the spec, independently)."""
    m = model.spec.motors[0]
    J = 1.0 + m.gear**2 * m.rotor_inertia
    a = m.gear**2 * (m.Ka * m.Kb / m.Ra + m.damping) / J
    beta = m.gear * m.Kb / (m.Ra * J)
    return np.array([[0.0, 1.0], [0.0, -a]]), np.array([[0.0], [beta]])


def min_energy_optimum(A, B, T, xf):
    """Minimum of int_0^T V^2 dt steering x(0) = 0 to x(T) = xf (controllability Gramian):
    V*(t) = B' e^{A'(T-t)} W(T)^{-1} xf, x*(t) = W(t) e^{A'(T-t)} W(T)^{-1} xf."""
    def gramian(t):
        return quad_vec(lambda s: expm(A * s) @ B @ B.T @ expm(A.T * s), 0.0, t, epsabs=1e-14, epsrel=1e-13)[0]

    lam = np.linalg.solve(gramian(T), xf)
    V = lambda t: float((B.T @ expm(A.T * (T - t)) @ lam)[0])
    x = lambda t: gramian(t) @ expm(A.T * (T - t)) @ lam
    return V, x, float(xf @ lam)


@pytest.fixture(scope="module")
def min_effort_plan():
    return optimize(DATA / "min_effort.yaml")


def test_min_effort_matches_the_gramian_closed_form(min_effort_plan):
    plan = min_effort_plan
    A, B = linear_motor_matrices(plan.model)
    V, x, J = min_energy_optimum(A, B, plan.T, np.array([1.0, 0.0]))
    assert plan.report.success and plan.report.constraint_violation < 1e-9
    assert plan.report.objective == pytest.approx(J, rel=1e-4)
    v_star = np.array([V(t) for t in plan.input_times])
    assert np.max(np.abs(plan.inputs["m1"] - v_star)) < 1e-4 * np.max(np.abs(v_star))
    x_star = np.array([x(t) for t in plan.t[::7]])
    assert np.max(np.abs(plan["shaft.q"][::7] - x_star[:, 0])) < 1e-4
    assert np.max(np.abs(plan["shaft.qd"][::7] - x_star[:, 1])) < 1e-4


def test_verification_resimulates_the_table_inputs(min_effort_plan, tmp_path):
    ver = min_effort_plan.verify(folder=tmp_path)
    assert ver.position_error < 1e-6 and ver.bounds_ok
    # the written CSV + snippet, pasted into the spec, reproduce the re-simulation
    spec = (DATA / "linear_motor.yaml").read_text().replace(
        "    input: 0 V", "    input: {type: table, csv: m1_vin.csv, interpolation: linear}")
    (tmp_path / "spec.yaml").write_text(spec)
    assert "csv: m1_vin.csv" in ver.files["snippet"].read_text()
    res = emdyn.compile(emdyn.load(tmp_path / "spec.yaml")).simulate(
        min_effort_plan.T, t_eval=min_effort_plan.t, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(res["shaft.q"], ver.result["shaft.q"], atol=1e-9)


def test_piecewise_constant_inputs_are_verified_as_hold_tables():
    task = load_task(DATA / "min_effort.yaml")
    plan = optimize(dataclasses.replace(task, parameterization="piecewise_constant"))
    assert plan.interpolation == "hold" and len(plan.input_times) == task.intervals
    assert plan.verify().position_error < 1e-6
    # the optimum of the coarser parameterization costs a little more than the continuous one
    A, B = linear_motor_matrices(plan.model)
    J = min_energy_optimum(A, B, plan.T, np.array([1.0, 0.0]))[2]
    assert J < plan.report.objective < 1.01 * J


def test_tracking_a_reachable_reference_recovers_its_input(min_effort_plan, tmp_path):
    """Tracking the closed-form optimal trajectory (a table) with no other term must give
    back the closed-form input: zero tracking error is reachable, and only by V*."""
    plan = min_effort_plan
    A, B = linear_motor_matrices(plan.model)
    V, x, _ = min_energy_optimum(A, B, plan.T, np.array([1.0, 0.0]))
    times = np.linspace(0.0, plan.T, 81)
    q_ref = [float(x(t)[0]) for t in times]
    tracking = f"{{weight: 1e4, signals: {{shaft.q: {{times: {[float(t) for t in times]}, values: {q_ref}}}}}}}"
    task = (DATA / "min_effort.yaml").read_text().replace("    input_effort: 1", f"    tracking: {tracking}")
    task = task.replace("spec: linear_motor.yaml", f"spec: {DATA / 'linear_motor.yaml'}")
    path = tmp_path / "track.yaml"
    path.write_text(task)
    tracked = optimize(path)
    # the only residual is the reference table's own linear interpolation error,
    # |q* - table| <= h^2/8 max|q*''|, so the cost is at most weight * T * that^2
    qdd = np.gradient(np.gradient(q_ref, times), times)
    bound = 1e4 * plan.T * ((times[1] - times[0]) ** 2 / 8 * np.max(np.abs(qdd))) ** 2
    assert tracked.report.objective < bound
    # V reaches q only through two integrations, so the last and first nodes are weakly
    # determined (0.08 V off at T); the middle half is pinned by the trajectory
    v_star = np.array([V(t) for t in tracked.input_times])
    middle = (tracked.input_times > 0.25 * plan.T) & (tracked.input_times < 0.75 * plan.T)
    assert np.max(np.abs(tracked.inputs["m1"] - v_star)[middle]) < 1e-3 * np.max(np.abs(v_star))


# -- failure -----------------------------------------------------------------------------------
def test_too_short_a_horizon_is_reported_infeasible():
    with pytest.raises(OptimizationError) as info:
        optimize(DATA / "too_short.yaml")
    exc = info.value
    assert "infeasible" in str(exc) and exc.status == "Infeasible_Problem_Detected"
    assert exc.report.constraint_violation > 0.1
    # the best iterate is there to inspect: it respects the 1 A limit it was given
    assert np.max(np.abs(exc.iterate["m1.i"][1:])) <= 1.0 + 1e-6


def test_task_errors_are_located_with_suggestions(write_spec):
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 1.5 s
          free_inputs: [m1, m4]
          bounds: {{current: 3 V, joints: {{j9: [0, 1]}}}}
          final: {{q: {{j1: 60 deg}}, qd: rest}}
          objective: {{resistive_energy: 1, final_time: 1, tracking: {{signals: {{tip.q: 0}}}}}}
          solvr: {{}}
        """, "task.yaml")
    with pytest.raises(SpecError) as info:
        load_task(path)
    text = str(info.value)
    for needle in ("task.yaml:5: optimize.free_inputs[1]: unknown motor 'm4'; did you mean 'm3'?",
                   "task.yaml:6: optimize.bounds.current: '3 V' has dimension", "unknown joint 'j9'",
                   "task.yaml:8: optimize.objective.final_time: final_time needs a free horizon",
                   "unknown signal 'tip.q'; did you mean 'tip.z'?",
                   "task.yaml:9: optimize.solvr: unknown field 'solvr'; did you mean 'solver'?"):
        assert needle in text, (needle, text)
    assert text.count("'3 V' has dimension") == 1  # a scalar bound is checked once, not per motor


def test_boundary_conditions_outside_the_bounds_are_task_errors(write_spec):
    """A final position outside its joint range, an initial one outside it, a final input
    over the V_in bound: infeasible before any dynamics, so said at the field (IPOPT said
    only "infeasible" after its iterations)."""
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 1.5 s
          bounds:
            vin: 100 V
            joints: {{j1: [-170 deg, 170 deg], j2: [10 deg, 90 deg]}}
          final: {{q: {{j1: 200 deg, j2: 45 deg}}, qd: rest, vin: {{m3: -150 V}}}}
          objective: {{resistive_energy: 1}}
        """, "task.yaml")
    with pytest.raises(SpecError) as info:
        load_task(path)
    text = str(info.value)
    for needle in ("task.yaml:8: optimize.final.q.j1: final position 200 deg lies outside the range "
                   "[-170 deg, 170 deg] of bounds.joints.j1",
                   "task.yaml:7: optimize.bounds.joints.j2: the spec's initial position 0 deg of joint 'j2' lies "
                   "outside this range [10 deg, 90 deg]",
                   "optimize.final.vin.m3: final input -150 V exceeds the |V_in| bound 100 V of motor 'm3'"):
        assert needle in text, (needle, text)
    assert "j1: final position" in text and text.count("lies outside") == 2  # j2's final 45 deg is inside


def test_a_motor_that_keeps_its_spec_input_does_not_make_the_task_infeasible(write_spec):
    """m3 keeps robot3's step of 100 N*mm from t = 0. The start-on-manifold rows (I'(0) = 0
    at a piecewise-linear start) covered every motor, and m3's, with V_in(0) fixed, was a
    nonzero constant: IPOPT reported 'infeasible' (violation 5.77) for a feasible task."""
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 1.5 s
          intervals: 12
          free_inputs: [m1, m2]
          final: {{q: {{j1: 60 deg, j2: -30 deg}}, qd: {{j1: 0, j2: 0}}}}
          objective: {{resistive_energy: 1}}
          solver: {{refine: 0}}
        """, "task.yaml")
    plan = optimize(path)
    assert plan.report.success, plan.report.status
    assert plan.report.constraint_violation < 1e-4  # IPOPT's tolerance, in SI units of the rows (measured 1.8e-6)


def test_a_failure_in_the_frictionless_stage_is_measured_on_that_stage(write_spec):
    """robot3 to a far pose in 0.25 s is infeasible, and IPOPT says so already in the first
    continuation stage (static friction off). The violation was measured on the spec's
    model, with friction: always N tau_c = 199 * 0.029 = 5.77 N m, whatever the task."""
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 0.25 s
          intervals: 20
          bounds: {{vin: 322 V, terminal_voltage: bus, current: peak, amplifier: 330 V}}
          final: {{q: {{j1: 60 deg, j2: -30 deg, j3: 45 deg}}, qd: rest}}
          objective: {{resistive_energy: 1}}
          solver: {{refine: 0}}
        """, "task.yaml")
    with pytest.raises(OptimizationError, match=r"looks infeasible.*IPOPT status Infeasible_Problem_Detected in "
                                                r"stage 1 of 2, static friction off; after") as info:
        optimize(path)
    friction = 199 * 0.029
    assert 0.1 < info.value.report.constraint_violation < 0.9 * friction  # measured 2.06


def test_task_files_are_told_apart_from_specs():
    assert is_task_file(SPECS / "robot3_rest_to_rest.yaml") and is_task_file(SPECS / "robot3_min_time.yaml")
    assert not is_task_file(SPECS / "robot3.yaml")
    with pytest.raises(SpecError) as info:  # one issue, not one per key a task lacks or a spec has
        load_task(SPECS / "robot3.yaml")
    assert [i.message for i in info.value.issues] == [
        "this file is a model spec (run `emdyn simulate` on it, or name it in a task's `spec:`), not an "
        "optimal-input task (format 'emdyn-task/1')"]


def _robot3_task(write_spec, line: str):
    """A task on robot3 with m1 and m2 free over 1 s, and ``line`` under ``optimize:``."""
    return write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 1 s
          free_inputs: [m1, m2]
          {line}
          objective: {{resistive_energy: 1}}
        """, "task.yaml")


@pytest.mark.parametrize("text, message", [
    ("{current: peek}", "optimize.bounds.current: 'peek' is neither a current nor a keyword; did you mean 'peak'? "
                        "Valid: [none, peak]"),
    ("{terminal_voltage: {m1: buss}}", "optimize.bounds.terminal_voltage.m1: 'buss' is neither a voltage nor a "
                                       "keyword; did you mean 'bus'? Valid: [bus, none]"),
    ("{vin: {m1: 100 V, m3: 50 V}}", "optimize.bounds.vin.m3: motor 'm3' keeps its spec input (free_inputs: ['m1', "
                                     "'m2']): a V_in bound applies to free inputs only"),
])
def test_misspelled_limit_keywords_and_a_bound_on_a_fixed_input(write_spec, text, message):
    """These said "'peek' is not '<number> <unit>'", and m3's bound was ignored silently."""
    with pytest.raises(SpecError) as info:
        load_task(_robot3_task(write_spec, f"bounds: {text}"))
    field, text = message.split(": ", 1)
    assert [i.message for i in info.value.issues if i.field == field] == [text], str(info.value)


def test_a_task_name_that_is_no_identifier_is_fine(write_spec, tmp_path):
    """The task's name (its file's stem by default) named the CasADi solver, which must be
    an identifier: 'robot3-fast' was a RuntimeError from CasADi."""
    from emdyn.optimization.solve import _Solver
    from emdyn.optimization.transcription import Collocation

    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'pendulum.yaml'}
        optimize:
          horizon: 0.5 s
          intervals: 4
          final: {{q: {{pivot: 20 deg}}}}
          objective: {{resistive_energy: 1}}
        """, "pendulum-fast.yaml")
    task = load_task(path)
    assert task.name == "pendulum-fast"
    col = Collocation(task, task.model.parameter_vector(), None)
    assert _Solver(col, task.solver, warm=False).fn.name() == "emdyn_pendulum_fast"


# -- residual vibration term -------------------------------------------------------------
def test_vibration_energy_is_elastic_plus_own_kinetic(write_spec):
    path = write_spec("""
        format: emdyn/1
        bodies:
          hub: {mass: 1 kg, inertia: {xx: 0.1, yy: 0.1, zz: 0.1}}
          panel: {mass: 2 kg, shape: {type: box, size: [1, 0.1, 0.01], center: [0.5, 0, 0]}}
        joints:
          j1: {type: revolute, parent: world, child: hub, axis: [0, 0, 1]}
          flex: {type: revolute, parent: hub, child: panel, axis: [0, 0, 1], parent_frame: {position: [0.2, 0, 0]}}
        force_elements:
          spring: {type: spring_damper, joint: flex, stiffness: 40, damping: 0.1, rest: 0.05}
        motors:
          m1: {catalog: be343j, joint: j1, gear: 10, driver: voltage, input: 0}
        """)
    model = emdyn.load(path)
    x = np.array([0.3, 0.2, 0.5, -1.5, 0.0])  # q1, q_flex, v1, v_flex, I
    p = model.parameter_vector()
    E = float(vibration_energy(model, x, p, ("spring",)))
    M = model.mass_matrix(x[:2])
    assert E == pytest.approx(0.5 * 40 * (0.2 - 0.05) ** 2 + 0.5 * M[1, 1] * 1.5**2, rel=1e-12)


# -- command line -------------------------------------------------------------------------------
def test_cli_optimize_writes_inputs_and_plot(tmp_path):
    fig = tmp_path / "fig.png"
    out = subprocess.run([sys.executable, "-m", "emdyn.cli.main", "optimize", str(DATA / "min_effort.yaml"),
                          "--out", str(tmp_path / "out"), "--plot", str(fig)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "Solve_Succeeded" in out.stdout and "max |optimizer - simulation|" in out.stdout
    assert (tmp_path / "out" / "m1_vin.csv").is_file() and (tmp_path / "out" / "inputs.yaml").is_file()
    assert fig.stat().st_size > 10000
    bad = subprocess.run([sys.executable, "-m", "emdyn.cli.main", "optimize", str(DATA / "too_short.yaml")],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and "infeasible" in bad.stderr


def test_cli_optimize_exits_3_when_the_resimulation_strays(tmp_path):
    """8 implicit-Euler intervals for 2 s: IPOPT solves the NLP, but the C
    re-simulation of its inputs strays from its motion by ~0.19 rad; the inputs are still
    written."""
    out = subprocess.run([sys.executable, "-m", "emdyn.cli.main", "optimize", str(DATA / "coarse_grid.yaml"),
                          "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert out.returncode == 3, out.stderr
    assert "Solve_Succeeded" in out.stdout and "verified: NO" in out.stdout
    assert "does not verify the plan" in out.stderr and "refine the grid" in out.stderr
    assert (tmp_path / "out" / "m1_vin.csv").is_file()


def test_a_limit_overshot_between_collocation_points_is_backed_off():
    """On the coarse grid the active 3 A current limit is overshot by 2.4 % between the
    collocation points; the NLP's limit is tightened by 1.5x the overshoot and re-solved,
    and the re-simulation then keeps the task's limit."""
    from emdyn.optimization.solve import BACKOFF_SAFETY
    from emdyn.optimization.verify import BOUND_OVERSHOOT, fine_times

    plan = optimize(DATA / "coarse_grid.yaml")
    (signal, factor), = plan.report.backoff
    assert signal == "m1.i" and 1 - BACKOFF_SAFETY * 0.03 < factor < 1 - BACKOFF_SAFETY * 0.02
    ver = plan.verify()
    check, = [b for b in ver.bounds if b.signal == "m1.i"]
    assert check.limit == 3.0 and check.collocation_max == pytest.approx(3.0 * factor, rel=1e-6)
    assert check.ok and check.simulation_max <= 3.0 * (1 + BOUND_OVERSHOOT)
    assert "m1.i limit backed off to 0.96" in str(plan.report) and not plan.report.backoff_note
    np.testing.assert_array_equal(ver.fine.t, fine_times(plan.collocation.fractions * plan.T))


def test_an_overshoot_of_an_inactive_limit_is_not_backed_off(tmp_path):
    """The optimizer's current stays at 1.9 A of 5 A; the simulation's 5.26 A comes from a
    grid too coarse for the motion: no back-off (it cannot help), the verification says it."""
    task = tmp_path / "coarse_inactive_limit.yaml"  # beside its spec: a task names files in its folder
    task.write_text((DATA / "coarse_inactive_limit.yaml").read_text())
    shutil.copy(SPECS / "motor_inertia.yaml", tmp_path / "motor_inertia.yaml")
    plan = optimize(task)
    assert plan.report.backoff == () and len(plan.report.stage_iterations) == 1
    ver = plan.verify()
    check, = [b for b in ver.bounds if b.signal == "m1.i"]
    assert check.collocation_max < 0.5 * check.limit and not check.ok and not ver.ok


def test_a_failed_back_off_re_solve_keeps_the_solution_before_it_and_says_so(monkeypatch):
    import emdyn.optimization.solve as solve

    class WarmFails(solve._Solver):  # the back-off's warm re-solve ends "infeasible"
        def __init__(self, col, options, warm):
            super().__init__(col, options, warm)
            self.fails = warm

        def stats(self):
            st = dict(super().stats())
            if self.fails:
                st["return_status"] = "Infeasible_Problem_Detected"
            return st

    monkeypatch.setattr(solve, "_Solver", WarmFails)
    plan = optimize(DATA / "coarse_grid.yaml")
    r = plan.report
    assert r.success and r.backoff == () and len(r.stage_iterations) == 2 and r.iterations == sum(r.stage_iterations)
    assert re.fullmatch(r"back-off pass 1 \(m1\.i at 0\.96\d*x\) ended in Infeasible_Problem_Detected; kept the "
                        r"solution before it", r.backoff_note), r.backoff_note
    check, = [b for b in plan.verify().bounds if b.signal == "m1.i"]
    assert check.collocation_max == pytest.approx(3.0, rel=1e-6) and not check.ok  # the untightened solution


def test_bound_verdicts_between_and_at_collocation_points():
    from emdyn.optimization.verify import BoundCheck

    between = BoundCheck("|m1.amplifier| [V]", 330.0, 330.0, 330.3, "m1.amplifier")  # 0.09 %
    assert between.ok and between.verdict() == "ok (+0.09% between collocation points, within 0.2%)"
    assert not BoundCheck("a", 330.0, 330.0, 331.0, "a").ok
    at_points = BoundCheck("a", 330.0, 330.1, 330.0, "a")
    assert not at_points.ok and at_points.verdict() == "VIOLATED at the collocation points"
    assert BoundCheck("a", 330.0, 329.0, 329.5, "a").verdict() == "ok"


# -- the shipped robot3 problems -------------------------------------------------------------------
def _check_bounds(plan, ver):
    """Bounds hold at every collocation point (to IPOPT's tolerance) and in the fine C
    re-simulation to 0.2 % -- between collocation points a limit is not imposed, and an
    active amplifier limit is overshot by the current loop's lag (measured 0.1 % on (b))."""
    from emdyn.optimization.verify import BOUND_OVERSHOOT, BOUND_TOLERANCE

    for b in ver.bounds:
        assert b.collocation_max <= b.limit * (1 + BOUND_TOLERANCE) + 1e-7, b
        assert b.simulation_max <= b.limit * (1 + BOUND_OVERSHOOT), b
    assert ver.ok, ver.problems


@pytest.mark.slow
def test_robot3_rest_to_rest_is_verified_below_a_milliradian():
    plan = optimize(SPECS / "robot3_rest_to_rest.yaml")
    assert plan.report.success and plan.report.constraint_violation < 1e-6
    ver = plan.verify()
    assert ver.position_error < 1e-3
    np.testing.assert_allclose(plan.x[-1, :3], np.radians([60, -30, 45]), atol=1e-9)
    np.testing.assert_allclose(ver.result.x[-1, :3], np.radians([60, -30, 45]), atol=1e-3)
    _check_bounds(plan, ver)
    # minimum resistive energy: the objective is the integral of sum Ra I^2 of the re-simulation
    loss = sum(ver.fine[f"m{k}.loss_resistive"] for k in (1, 2, 3))
    assert np.trapezoid(loss, ver.fine.t) == pytest.approx(plan.report.objective, rel=1e-3)


@pytest.mark.slow
def test_robot3_min_time_is_faster_and_verified():
    plan = optimize(SPECS / "robot3_min_time.yaml")
    ver = plan.verify()
    assert plan.report.success and 0.1 < plan.T < 1.5
    assert ver.position_error < 1e-3
    _check_bounds(plan, ver)
    # minimum time rides a limit: some motor's current or amplifier is at its bound
    assert any(b.collocation_max > 0.99 * b.limit for b in ver.bounds if "amplifier" in b.name or ".i|" in b.name)


def test_emdyn_optimize_is_callable_as_a_function(min_effort_plan):
    import emdyn.optimization

    plan = emdyn.optimize(DATA / "min_effort.yaml")
    assert plan.report.objective == pytest.approx(min_effort_plan.report.objective, rel=1e-12)


# -- final input value -----------------------------------------------------------------------
def test_final_vin_pins_the_last_input_node():
    """``final: {vin: {m1: 0 V}}`` holds V_in(T) at 0; in continuous time that costs
    nothing (the Gramian optimum ends at V*(T) != 0, but a vanishing sliver of input can
    undo it), so the pinned optimum lies above J* by a margin that shrinks with the grid."""
    task = load_task(DATA / "min_effort.yaml")
    A, B = linear_motor_matrices(task.model)
    V, _, J = min_energy_optimum(A, B, task.horizon.T, np.array([1.0, 0.0]))
    assert abs(V(task.horizon.T)) > 0.1 * abs(V(0.0))  # the constraint is active
    gaps = []
    for n in (20, 40):
        plan = optimize(dataclasses.replace(task, intervals=n, final_vin={"m1": 0.0}))
        assert plan.report.success and plan.inputs["m1"][-1] == 0.0
        assert plan.verify().position_error < 1e-6
        gaps.append(plan.report.objective / J - 1)
    assert 0 < gaps[1] < 0.6 * gaps[0] and gaps[0] < 0.1


def test_a_tracking_reference_with_a_wrong_unit_says_so(write_spec):
    """'3 V' for an angle was "invalid reference expression: unexpected 'V'"."""
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {SPECS / 'robot3.yaml'}
        optimize:
          horizon: 1 s
          objective: {{tracking: {{signals: {{j1.q: 3 V}}}}}}
        """, "task.yaml")
    with pytest.raises(SpecError) as info:
        load_task(path)
    assert [i.message for i in info.value.issues] == ["'3 V' has dimension [mass] * [length] ** 2 / [time] ** 3 / "
                                                      "[current]; expected angle in rad or a compatible unit"]


def test_qd_hold_leaves_a_static_state_that_the_last_input_holds(write_spec):
    """The pendulum to 30 deg in 1 s, then simulated on for 0.5 s with the inputs' last node
    held. ``qd: rest`` is zero rate at T only: the held input need not balance gravity and
    the pendulum moves on (measured 0.0755 deg); ``qd: hold`` adds x'(T) = 0, a static state,
    and it stays (5e-7 deg)."""
    sim = emdyn.compile(emdyn.load(SPECS / "pendulum.yaml"))
    drift = {}
    for qd in ("rest", "hold"):
        path = write_spec(f"""
            format: emdyn-task/1
            spec: {SPECS / 'pendulum.yaml'}
            optimize:
              horizon: 1 s
              intervals: 20
              final: {{q: {{pivot: 30 deg}}, qd: {qd}}}
              objective: {{resistive_energy: 1}}
            """, f"{qd}.yaml")
        plan = optimize(path)
        assert plan.task.final_hold == (qd == "hold")
        ver = plan.verify()  # a hold plan's verification also simulates past T
        assert (ver.hold_drift is None) == (qd == "rest") and (qd == "rest" or ver.hold_drift < 1e-6)
        res = sim.simulate(1.5, t_eval=np.linspace(0.0, 1.5, 301), inputs=plan.input_signals(), rtol=1e-9, atol=1e-11)
        after = res.t >= 1.0
        assert np.degrees(res["pivot.q"][after][0]) == pytest.approx(30.0, abs=1e-3)
        drift[qd] = np.degrees(np.ptp(res["pivot.q"][after]))
    assert drift["hold"] < 1e-4 < 0.01 < drift["rest"], drift


def test_final_vin_must_name_a_free_input(write_spec):
    """m3 is a motor, but it keeps its spec input (this said "unknown free input 'm3'; did
    you mean 'm2'?")."""
    with pytest.raises(SpecError) as info:
        load_task(_robot3_task(write_spec, "final: {vin: {m3: 0 V, m1: 2 A}}"))
    text = str(info.value)
    assert "optimize.final.vin.m3: motor 'm3' keeps its spec input" in text and "optimize.final.vin.m1: '2 A'" in text
    assert "optimize.final.vin.m3: unknown free input" not in text  # it named m2 as the nearest


# -- residual vibration, measured apart from rigid motion -----------------------------------------
def test_rigid_relative_vibration_energy_closed_form(write_spec):
    """Hub (rigid, motor-driven) + sprung panel: E_vib = 1/2 k (q2 - rest)^2
    + 1/2 (M11 - M01^2 / M00) v2^2 -- the hub's speed does not enter."""
    from emdyn.optimization.vibration import rigid_velocity_columns, vibration_energy_function

    path = write_spec("""
        format: emdyn/1
        bodies:
          hub: {mass: 1 kg, inertia: {xx: 0.1, yy: 0.1, zz: 0.1}}
          panel: {mass: 2 kg, shape: {type: box, size: [1, 0.1, 0.01], center: [0.5, 0, 0]}}
        joints:
          j1: {type: revolute, parent: world, child: hub, axis: [0, 0, 1]}
          flex: {type: revolute, parent: hub, child: panel, axis: [0, 0, 1], parent_frame: {position: [0.2, 0, 0]}}
        force_elements:
          spring: {type: spring_damper, joint: flex, stiffness: 40, damping: 0.1, rest: 0.05}
        motors:
          m1: {catalog: be343j, joint: j1, gear: 10, driver: voltage, input: 0}
        """)
    model = emdyn.load(path)
    assert rigid_velocity_columns(model) == [0]
    p = model.parameter_vector()
    fn = vibration_energy_function(model)
    m = model.spec.motors[0]
    for x in ([0.3, 0.2, 0.5, -1.5, 0.7], [0.0, 0.05, 3.0, 0.0, 0.0], [1.0, -0.4, 0.0, 2.0, 0.0]):
        x = np.array(x)
        M = model.mass_matrix(x[:2]).copy()
        M[0, 0] += m.gear**2 * m.rotor_inertia  # the rotor, reflected through the gear
        expected = 0.5 * 40 * (x[1] - 0.05) ** 2 + 0.5 * (M[1, 1] - M[0, 1] ** 2 / M[0, 0]) * x[3] ** 2
        assert float(fn(x, p)) == pytest.approx(expected, rel=1e-12, abs=1e-15)


# -- (c) the antenna slew ----------------------------------------------------------------------------
ANTENNA_T = 3.0
#: Free vibration watched after T [s]: ~7 periods of the first mode (3.68 Hz).
ANTENNA_SETTLE = 2.0


def test_antenna_slew_spec_is_the_exact_in_plane_antenna(compiled):
    """specs/antenna_slew.yaml is antenna.yaml's in-plane part: its numbers are the
    flexible expansion's, and driven by its (cosine) input both models move identically."""
    from emdyn.optimization.vibration import residual_vibration
    from emdyn.spec.loader import load_spec

    full_spec, red = load_spec(SPECS / "antenna.yaml"), emdyn.load(SPECS / "antenna_slew.yaml")
    bodies = {b.name: b for b in red.spec.bodies}
    springs = {f.name: f for f in red.spec.force_elements}
    for exp in full_spec.flexible:
        for b in exp.bodies:
            if b.mass > 0:
                assert bodies[b.name].mass == b.mass and bodies[b.name].com == b.com
                np.testing.assert_array_equal(bodies[b.name].inertia, b.inertia)
        for s in exp.springs:
            if s.name.endswith("_by_k"):
                assert (springs[s.name].stiffness, springs[s.name].damping) == (s.stiffness, s.damping)
    assert len(springs) == 18 and red.tree.nv == 22 and len(red.states) == 46
    full = emdyn.load(SPECS / "antenna.yaml")
    cosine = red.inputs[1].signal
    te = np.linspace(0.0, ANTENNA_T + ANTENNA_SETTLE, 501)
    kw = {"t_eval": te, "rtol": 1e-10, "atol": 1e-12}
    rf = compiled("antenna").simulate(ANTENNA_T + ANTENNA_SETTLE, inputs={"m2": cosine}, **kw)
    rr = compiled("antenna_slew").simulate(ANTENNA_T + ANTENNA_SETTLE, **kw)
    for name in ("hinge2.q", "tip.x", "tip.z", "energy.kinetic", "energy.potential"):
        assert np.max(np.abs(rf[name] - rr[name])) < 1e-8, name
    # the out-of-plane coordinates of the full model stay at zero
    out_of_plane = [k for k, n in enumerate(full.state_names) if n.endswith(("_tx.q", "_bz.q", "float.py"))]
    assert np.max(np.abs(rf.x[:, out_of_plane])) < 1e-12
    Ef = residual_vibration(full, rf, t_from=ANTENNA_T)[1]
    Er = residual_vibration(red, rr, t_from=ANTENNA_T)[1]
    np.testing.assert_allclose(Ef, Er, rtol=1e-6)
    # the baseline is calibrated: the plain cosine brings hinge2 to 30 deg at T
    k = np.searchsorted(te, ANTENNA_T)
    assert rf["hinge2.q"][k] == pytest.approx(np.radians(30.0), abs=1e-8)


@pytest.mark.slow
def test_antenna_slew_leaves_far_less_vibration_than_a_cosine(compiled):
    """(c): solved on the in-plane antenna, re-simulated on the full 3-D antenna (61 DOF)
    with V_in = 0 after T. The measure is the vibration energy apart from rigid motion
    (emdyn.optimize.vibration), at T and averaged over the free vibration after it."""
    from emdyn.optimization.vibration import residual_vibration

    plan = optimize(SPECS / "antenna_slew_task.yaml")
    assert plan.report.success and plan.report.constraint_violation < 1e-4
    assert plan["hinge2.q"][-1] == pytest.approx(np.radians(30.0), abs=1e-9) and plan["hinge2.qd"][-1] == 0.0
    assert plan.inputs["m2"][0] == pytest.approx(0.0, abs=1e-6) and plan.inputs["m2"][-1] == 0.0
    ver = plan.verify()
    assert ver.position_error < 1e-3
    _check_bounds(plan, ver)
    full = emdyn.load(SPECS / "antenna.yaml")
    te = np.linspace(0.0, ANTENNA_T + ANTENNA_SETTLE, 1001)
    k = np.searchsorted(te, ANTENNA_T)
    runs = {}
    for name, signal in (("optimized", plan.input_signals()["m2"]), ("cosine", plan.model.inputs[1].signal)):
        res = compiled("antenna").simulate(ANTENNA_T + ANTENNA_SETTLE, t_eval=te, inputs={"m2": signal},
                                           rtol=1e-10, atol=1e-12)
        runs[name] = (res, residual_vibration(full, res, t_from=ANTENNA_T)[1])
    res, E = runs["optimized"]
    cos_res, E_cos = runs["cosine"]
    # the slew: 30 deg at T and at rest -- hinge2 holds still while the cosine's drifts
    assert np.degrees(res["hinge2.q"][k]) == pytest.approx(30.0, abs=0.01)
    assert np.degrees(np.ptp(res["hinge2.q"][k:])) < 0.02 < 1.0 < np.degrees(np.ptp(cos_res["hinge2.q"][k:]))
    # bounds on the full model too
    assert np.max(np.abs(res["m2.i"])) < 32.2 and np.max(np.abs(res["m2.v"])) < 340
    # vibration: measured 1083x less at T and 4996x less over the 2 s after it (1412x and
    # 6963x before the start rows left out the fixed motor m1: IPOPT's lower optimum of the
    # task's objective, 0.01721 against 0.01809, trades some of it for resistive energy);
    # asserted at half of that, for other platforms' round-off in IPOPT's path
    assert E[0] < E_cos[0] / 500 and E.mean() < E_cos.mean() / 2500


def test_current_and_amplifier_bounds_are_refused_in_ideal_mode(write_spec):
    """Ideal mode has no motor current state and no amplifier: a bound on either is a task
    error (it was dropped silently, or raised inside the transcription)."""
    text = (SPECS / "robot3.yaml").read_text()
    assert "\nmode:" not in text  # robot3 takes the default mode, motor
    spec = write_spec("mode: ideal\n" + text, "ideal.yaml")
    for bound in ("current: 3 A", "amplifier: 300 V"):
        path = write_spec(f"""
            format: emdyn-task/1
            spec: {spec}
            optimize:
              horizon: 1.5 s
              bounds: {{{bound}}}
              final: {{q: {{j1: 60 deg}}, qd: rest}}
              objective: {{input_effort: 1}}
            """, "task.yaml")
        with pytest.raises(SpecError) as info:
            load_task(path)
        key = bound.split(":")[0]
        assert f"task.yaml:5: optimize.bounds.{key}: the spec's mode is ideal" in str(info.value), str(info.value)
    # the default current bound (peak) does not apply there, and that is no error
    path = write_spec(f"""
        format: emdyn-task/1
        spec: {spec}
        optimize:
          horizon: 1.5 s
          final: {{q: {{j1: 60 deg}}, qd: rest}}
          objective: {{input_effort: 1}}
        """, "task.yaml")
    task = load_task(path)
    assert all(v is None for v in task.bounds.current.values())


def test_the_bound_check_samples_every_interval_of_a_refined_grid():
    from emdyn.optimization.verify import BOUND_SAMPLES_PER_INTERVAL, fine_times

    edges = np.array([0.0, 0.5, 0.5 + 1e-3, 1.0])  # a refined grid: one interval 500x shorter
    t = fine_times(edges)
    assert len(t) == 3 * BOUND_SAMPLES_PER_INTERVAL + 1 and t[0] == 0.0 and t[-1] == 1.0
    assert np.all(np.diff(t) > 0)
    assert np.count_nonzero((t >= 0.5) & (t < 0.5 + 1e-3)) == BOUND_SAMPLES_PER_INTERVAL


def test_the_back_off_check_is_reused_by_verify(min_effort_plan, tmp_path):
    """optimize() re-simulates its plan once for the back-off check; plan.verify() with the
    same tolerances reuses those simulations (and still writes its files)."""
    from emdyn.optimization.verify import VERIFY_ATOL, VERIFY_RTOL

    rtol, atol, checked = min_effort_plan._checked
    assert (rtol, atol) == (VERIFY_RTOL, VERIFY_ATOL)
    ver = min_effort_plan.verify(folder=tmp_path)
    assert ver.result is checked.result and ver.fine is checked.fine and ver.files
    other = min_effort_plan.verify(rtol=1e-8)
    assert other.result is not checked.result and other.position_error < 1e-6
