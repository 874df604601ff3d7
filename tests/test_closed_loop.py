"""A sampled controller in the loop (Simulator.closed_loop): the exact discrete-time
solution of a linear plant, agreement with simulate() on the same held inputs, energy,
and every way a controller can go wrong."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from scipy.integrate import simpson
from scipy.linalg import expm

import emdyn
from emdyn.electrical import signals as sig
from emdyn.errors import SimulationError
from emdyn.sim.closed_loop import sample_times

from conftest import ROOT
from test_simulate import _net_power, _stored_energy


def _motor_inertia_matrices(model):
    """(A, b) of x' = A x + b V for motor_inertia's states (q, w, I), from the model's own
    parameter table (the same hand derivation as test_model_physics)."""
    p = dict(zip(model.parameters.names, model.parameters.values))
    g = lambda k: p[f"motors.m1.{k}"]
    N = g("gear")
    J = p["bodies.flywheel.inertia.zz"] + N**2 * g("rotor_inertia")
    A = np.array([[0, 1, 0],
                  [0, -N**2 * g("damping") / J, N * g("Kb") / J],
                  [0, -g("Ka") * N / g("La"), -g("Ra") / g("La")]])
    return A, np.array([0.0, 0.0, 1.0 / g("La")])


def _zoh(A, b, T):
    """Exact zero-order-hold discretisation: x_{k+1} = Phi x_k + gamma u_k."""
    aug = np.zeros((4, 4))
    aug[:3, :3], aug[:3, 3] = A, b
    E = expm(aug * T)
    return E[:3, :3], E[:3, 3]


#: The PI speed loop of the linear plant: period [s], speed target [rad/s], gains [V s/rad,
#: V/rad], samples; gains of a loop that settles in 0.3 s.
PI_LOOP = {"T": 2e-3, "w_ref": 4.0, "kp": 0.5, "ki": 100.0, "n": 200}


def _pi_command(x, integral):
    return PI_LOOP["kp"] * (PI_LOOP["w_ref"] - x[1]) + PI_LOOP["ki"] * integral


def _pi_reference(model):
    """The PI loop closed on the exact discretisation: the states at the n + 1 samples."""
    A, b = _motor_inertia_matrices(model)
    Phi, gamma = _zoh(A, b, PI_LOOP["T"])
    x, integral, ref = np.zeros(3), 0.0, [np.zeros(3)]
    for _ in range(PI_LOOP["n"]):
        u = _pi_command(x, integral)
        integral += PI_LOOP["T"] * (PI_LOOP["w_ref"] - x[1])
        x = Phi @ x + gamma * u
        ref.append(x)
    return np.array(ref)


def test_sampled_speed_loop_matches_the_exact_discrete_time_solution(compiled):
    """PI speed control of the linear motor_inertia plant at 2 ms: the states at every
    sample against x_{k+1} = Phi x_k + gamma u_k from the matrix exponential."""
    sim = compiled("motor_inertia")
    T, n, w_ref = PI_LOOP["T"], PI_LOOP["n"], PI_LOOP["w_ref"]
    ref = _pi_reference(sim.model)
    memory = {"integral": 0.0}

    def controller(t, state):
        u = _pi_command(state.x, memory["integral"])
        memory["integral"] += T * (w_ref - state["shaft.qd"])
        return {"m1": u}

    scale = np.max(np.abs(ref), axis=0)
    errors = {}
    for rtol in (1e-6, 1e-8, 1e-10):
        memory["integral"] = 0.0
        res = sim.closed_loop(controller, T, n * T, rtol=rtol, atol=rtol * 1e-2)
        assert np.allclose(res.t, np.arange(n + 1) * T, rtol=0, atol=1e-15)
        errors[rtol] = np.max(np.abs(res.x - ref) / scale)
    # measured 3.1e-5, 2.7e-7, 1.9e-9: the integration error, falling with rtol; a
    # controller that saw the state one sample late would be off by ~1e-1
    assert errors[1e-10] < 2e-8, errors
    assert errors[1e-8] < errors[1e-6] / 10 and errors[1e-10] < errors[1e-8] / 10, errors
    # the loop is live: the speed settles near the reference, the current moved through
    assert abs(res["shaft.qd"][-1] - w_ref) < 0.01 * w_ref
    assert np.max(np.abs(res["m1.i"])) > 0.1
    # the held inputs are the outputs m1.vin: at t_k the value held up to t_k (the left
    # limit, as simulate's outputs at an input step), from t = 0 the first command
    integral, held = 0.0, []
    for x in ref[:-1]:
        held.append(_pi_command(x, integral))
        integral += T * (w_ref - x[1])
    np.testing.assert_allclose(res["m1.vin"], [held[0], *held], rtol=1e-6)


@pytest.mark.parametrize("name, level", [("robot3", 0.06), ("fourbar", 12.0)])
def test_held_inputs_agree_with_simulate_on_the_same_step_signals(compiled, name, level):
    """A controller that plays back a precomputed sequence is simulate() with step
    inputs at the sample times: the same restarts, so the same trajectory (fourbar: a
    closed loop, its constraints re-solved at every restart)."""
    sim = compiled(name)
    T, n = 0.05, 20
    times = sample_times(n * T, T)[:-1]
    names = [i.name for i in sim.model.inputs]
    rng = np.random.default_rng(3)
    levels = rng.uniform(-level, level, size=(n, len(names)))

    def playback(t, state):
        return levels[int(round(t / T))]

    res = sim.closed_loop(playback, T, n * T, dt=0.01, rtol=1e-9, atol=1e-11)
    ref = sim.simulate(n * T, dt=0.01, rtol=1e-9, atol=1e-11, order_wait=True,  # as closed_loop
                       inputs={input_name: sig.step(times, levels[:, i], initial=levels[0, i])
                               for i, input_name in enumerate(names)})
    assert res.t.shape == ref.t.shape and np.allclose(res.t, ref.t, rtol=0, atol=1e-15)
    # the differential states (a loop's multipliers are algebraic: BDF's raw values of
    # them wander after a restart; the outputs use them solved again from q, v)
    diff = [not s.algebraic for s in sim.model.states]
    scale = np.max(np.abs(ref.x[:, diff]), axis=0)
    err_x = np.max(np.abs(res.x[:, diff] - ref.x[:, diff]) / scale)
    err_y = np.max(np.abs(res.y - ref.y)) / np.max(np.abs(ref.y))
    # measured: robot3 identical (the same 6990 steps; without order_wait on the simulate
    # side 7137 steps and 1.6e-7); fourbar 4.2e-8 / 4.2e-8 (equal up to the first restart,
    # then 20476 steps against 20399: a fresh run's start and a restart inside one run set
    # up the loop's initialisation differently, not traced)
    assert err_x < 1e-7 and err_y < 1e-7, (err_x, err_y)
    assert res.solver.stats["restarts"] == n - 1
    if name == "robot3":  # the same steps: every counter summed over the samples is simulate's
        for counter in ("steps", "residual_evals", "newton_evals", "error_test_failures"):
            assert res.solver.stats[counter] == ref.solver.stats[counter], counter


def _robot3_pd(model, kp: float, kd: float):
    """A PD law on robot3's joint angles toward [0.3, -0.2, 0.1] rad (gains [V/rad],
    [V s/rad]), and the indices of the angles in the state."""
    target = np.array([0.3, -0.2, 0.1])
    q_idx = [model.state_names.index(f"j{k}.q") for k in (1, 2, 3)]
    v_idx = [model.state_names.index(f"j{k}.qd") for k in (1, 2, 3)]

    def pd(t, state):
        x = state.x
        return kp * (target - x[q_idx]) - kd * x[v_idx]

    return pd, q_idx


def test_order_wait_keeps_the_accuracy_of_a_restart_every_sample(compiled):
    """robot3 under a 1 kHz PD law: the inputs jump at every sample, so every sample is a
    restart. Against the loop at rtol 1e-10, closed_loop (always with order_wait) and
    simulate() playing the same held inputs with order_wait stay near rtol; with the
    DASSL/IDA order rule, the order falls to 1-2 late in every sample, ten times further
    off for about as many steps (runtime/bdf.h, "Order selection")."""
    sim = compiled("robot3")
    pd, q_idx = _robot3_pd(sim.model, kp=50.0, kd=5.0)

    T, t_end, rtol = 1e-3, 0.2, 1e-6
    ref = sim.closed_loop(pd, T, t_end, rtol=1e-10, atol=1e-12)
    res = sim.closed_loop(pd, T, t_end, rtol=rtol, atol=rtol * 1e-2)
    assert np.max(np.abs(ref.x[-1, q_idx] - ref.x[0, q_idx])) > 0.05  # it moved
    err_loop = np.max(np.abs(res.x[:, q_idx] - ref.x[:, q_idx]))
    names = [i.name for i in sim.model.inputs]
    held = {n: sig.step(ref.t[1:-1], ref[n][2:], initial=ref[n][1]) for n in names}  # the value set at each sample
    errors, steps = {}, {}
    for wait in (True, False):
        run = sim.simulate(t_end, t_eval=ref.t, rtol=rtol, atol=rtol * 1e-2, order_wait=wait, inputs=held)
        errors[wait] = np.max(np.abs(run.x[:, q_idx] - ref.x[:, q_idx]))
        steps[wait] = run.solver.stats["steps"]
    # measured (rad): closed_loop 1.04e-6; simulate 1.07e-6 with the wait (13609 steps),
    # 1.04e-5 without (13177 steps)
    assert err_loop < 3 * rtol and errors[True] < 3 * rtol, (err_loop, errors)
    assert errors[False] > 5 * errors[True], errors
    assert steps[True] < 1.1 * steps[False], steps


def test_energy_balance_holds_under_a_pd_controller(compiled):
    """robot3 driven by a 1 kHz PD law on the joint angles: over every sample interval
    the change of the stored energy is the work of the motors' net power (the check
    simulate() passes, test_simulate). The power jumps with the held input at each
    sample, so it is integrated interval by interval, from just after the jump, on
    output times clustered where the ~15 us current transient follows it."""
    sim = compiled("robot3")
    pd, q_idx = _robot3_pd(sim.model, kp=0.5, kd=0.05)

    T, t_end, rtol = 1e-3, 0.2, 1e-8
    samples = sample_times(t_end, T)
    after = np.concatenate([[1e-12], np.geomspace(1e-8, T, 80)])  # 1e-12 s: the right limit
    t = np.unique(np.concatenate([samples] + [k + after for k in samples[:-1]]))
    res = sim.closed_loop(pd, T, t_end, t_eval=t[t <= t_end], rtol=rtol, atol=1e-10)
    assert res.complete
    assert np.max(np.abs(res.x[-1, q_idx] - res.x[0, q_idx])) > 0.05  # it moved
    e, power = _stored_energy(res), _net_power(res, sim.model)
    at = np.searchsorted(res.t, samples)  # rows of the sample times (left limits)
    works = np.array([simpson(power[a + 1:b + 1], x=res.t[a + 1:b + 1])  # from the right limit on
                      for a, b in zip(at, at[1:])])
    # as in test_simulate: the worst gap between energy change and work since t = 0
    gap = (e[at[1:]] - e[0]) - np.cumsum(works)
    residual = np.max(np.abs(gap)) / (np.sum(np.abs(works)) + np.max(np.abs(e - e[0])))
    assert residual < 100 * rtol  # the bound simulate() is held to
    assert residual < 10 * rtol, residual  # measured 1.1e-8 (3.6e-8 before order_wait)


def test_a_failing_controller_keeps_the_run_so_far(compiled):
    sim = compiled("motor_inertia")

    def controller(t, state):
        if t > 0.0105:
            raise RuntimeError("sensor lost")
        return [6.0]

    with pytest.raises(SimulationError, match=r"t = 0\.011 s .*the controller raised RuntimeError: sensor lost") as err:
        sim.closed_loop(controller, 1e-3, 0.05)
    partial = err.value.result
    assert isinstance(err.value.__cause__, RuntimeError)
    assert not partial.complete and partial.solver.status == "CONTROLLER_FAILED"
    assert partial.t[-1] == pytest.approx(0.011) and len(partial.t) == 12
    assert partial["shaft.qd"][-1] > 0.0 and np.all(partial["m1.vin"] == 6.0)


@pytest.mark.parametrize("command, message", [
    ({"m1": float("nan")}, r"m1\.vin = nan at t = 0 s; a finite number"),
    ({"m9": 1.0}, r"unknown input 'm9' at t = 0 s; inputs are \['m1\.vin'\]"),
    ({}, r"no value for \['m1\.vin'\]"),
    ([1.0, 2.0], r"returned 2 values at t = 0 s; the model has 1 input \['m1\.vin'\]"),
    ({"m1": "fast"}, r"m1\.vin = 'fast'"),
    ({"m1": True}, r"m1\.vin = True at t = 0 s; a finite number"),
    ([True], r"returned list at t = 0 s"),
    (["2"], r"returned list at t = 0 s"),
    ([10**400], r"returned list at t = 0 s"),
    ({"m1": 10**400}, r"m1\.vin = 1000.* at t = 0 s; a finite number"),
    ({"m1": 1e51}, r"m1\.vin = 1e\+51 at t = 0 s; \|value\| <= 1e\+50"),
    ([-1e51], r"m1\.vin = -1e\+51 at t = 0 s; \|value\| <= 1e\+50"),
    (np.ma.masked_array([1.0], mask=[True]), r"returned MaskedArray at t = 0 s"),
    ({"m1": 1.0, "m1.vin": 2.0}, r"set m1\.vin twice at t = 0 s"),
    ("fast", r"returned str at t = 0 s; return a mapping \{input name: value\} or 1 number in"),
    (None, r"returned NoneType at t = 0 s"),
])
def test_a_bad_command_is_a_clear_error_at_its_sample(compiled, command, message):
    sim = compiled("motor_inertia")
    with pytest.raises(SimulationError, match=message) as err:
        sim.closed_loop(lambda t, s: command, 1e-3, 0.01)
    partial = err.value.result
    assert err.value.t == 0.0 and len(partial.t) == 0
    assert partial.solver.stats["t_reached"] == 0.0 and partial.solver.stats["steps"] == 0


def test_a_too_large_command_later_keeps_the_samples_before(compiled):
    """A command beyond the bound of every signal value, set at the third sample: refused
    there, with the two samples before kept (it used to pass, and the Result's step signals
    refused it after the whole run, losing it)."""
    sim = compiled("motor_inertia")
    with pytest.raises(SimulationError, match=r"t = 0\.002 s .*\|value\| <= 1e\+50") as err:
        sim.closed_loop(lambda t, s: [1e51 if t > 1.5e-3 else 6.0], 1e-3, 0.01)
    partial = err.value.result
    assert partial.t[-1] == pytest.approx(0.002) and np.all(partial["m1.vin"] == 6.0)


def test_integrator_failure_says_when_and_keeps_the_samples_before(compiled):
    sim = compiled("motor_inertia")
    with pytest.raises(SimulationError, match=r"failed at t = .*BDF_TOO_MUCH_WORK") as err:
        sim.closed_loop(lambda t, s: [24.0], 1e-3, 0.01, max_steps_per_sample=5, rtol=1e-10)
    partial = err.value.result
    assert not partial.complete and partial.solver.status == "BDF_TOO_MUCH_WORK"


@pytest.mark.parametrize("kwargs, message", [
    ({"period": 0.0}, r"`period` must be a finite number > 0"),
    ({"period": float("inf")}, r"`period` must be a finite number > 0"),
    ({"t_end": -1.0}, r"`t_end` must be a finite number > 0"),
    ({"dt": 0.0}, r"`dt` must be a finite number > 0"),
    ({"x0": [0.0, 0.0]}, r"`x0` must have 3 entries"),
    ({"t_eval": [0.0, 0.02]}, r"`t_eval` runs to 0.02 s, past `t_end` = 0.01 s"),
    ({"t_eval": [0.005, 0.001]}, r"`t_eval` must be non-decreasing"),
    ({"t_eval": [0.0], "dt": 1e-3}, r"give `dt` or `t_eval`, not both"),
    ({"rtol": 0.0}, r"`rtol` must be a number in \(0, 1\), got 0.0"),
    ({"rtol": 3.0}, r"`rtol` must be a number in \(0, 1\), got 3.0"),
    ({"max_order": 9}, r"`max_order` must be a whole number in 1..5, got 9"),
    ({"max_step": -1.0}, r"`max_step` must be a finite number >= 0"),
    ({"max_steps_per_sample": 0}, r"`max_steps_per_sample` must be a whole number in 1\.\.9223372036854775807"),
    ({"max_steps_per_sample": 2**64},
     r"`max_steps_per_sample` must be a whole number in 1\.\..*got 18446744073709551616"),
    ({"x0": [float("nan"), 0.0, 0.0]}, r"`x0` must be finite"),
    ({"atol": -1.0}, r"`atol` must be finite and > 0 for every state"),
    ({"period": 1e-12, "t_end": 1.0}, r"t_end / period = 1e\+12 samples; at most 10000000"),
])
def test_bad_arguments_are_refused_before_any_run(compiled, kwargs, message):
    sim = compiled("motor_inertia")
    args = {"period": 1e-3, "t_end": 0.01, **kwargs}
    calls = []
    with pytest.raises(ValueError, match=message):
        sim.closed_loop(lambda t, s: calls.append(t) or [1.0], **args)
    assert not calls  # refused before the controller acted (it may hold state, or drive hardware)


def test_state_view_names_the_states(compiled):
    sim = compiled("motor_inertia")
    seen = {}

    def controller(t, state):
        seen.update(state)
        with pytest.raises(KeyError, match=r"no state 'j1.q'; states are \['shaft.q', 'shaft.qd', 'm1.i'\]"):
            state["j1.q"]
        return [0.0]

    sim.closed_loop(controller, 1e-3, 2e-3)
    assert set(seen) == {"shaft.q", "shaft.qd", "m1.i"}


def test_sample_times_end_at_t_end():
    assert np.allclose(sample_times(0.01, 3e-3), [0.0, 3e-3, 6e-3, 9e-3, 0.01])
    assert len(sample_times(3.0, 1e-3)) == 3001  # 3 / 1e-3 round-off is not an extra sample


def test_c_plant_behind_a_pipe_runs_the_same_loop(tmp_path, compiled):
    """hil_main.c (emdyn_advance per sample), built as documented and driven line by line
    through its pipes by the PI loop above: the exact ZOH solution again, with no Python
    in the plant; then a malformed line is refused with its number, and a sample that
    fails says the state it leaves."""
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / "motor_inertia_hil"
    cmd = ["cc", "-O2", "-std=c99", f"-I{runtime}", "-DEMDYN_MODEL=emdyn_motor_inertia_model",
           *sorted(str(p) for p in (ROOT / "generated" / "motor_inertia").glob("*.c")),
           *sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "hil_main.c"), "-lm",
           "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True)
    model = compiled("motor_inertia").model
    T, n, w_ref = PI_LOOP["T"], PI_LOOP["n"], PI_LOOP["w_ref"]
    plant = subprocess.Popen([str(exe), "1e-10", "1e-12"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, bufsize=1)
    assert plant.stdout.readline().strip().split(",") == ["t", *model.state_names]
    rows = [[float(v) for v in plant.stdout.readline().split(",")]]
    integral = 0.0
    for k in range(n):
        x = np.array(rows[-1][1:])
        u = _pi_command(x, integral)
        integral += T * (w_ref - x[1])
        plant.stdin.write(f"{(k + 1) * T!r} {float(u)!r}\n")
        rows.append([float(v) for v in plant.stdout.readline().split(",")])
    plant.stdin.write("0.1 1.0\n")  # a time not after the last
    plant.stdin.close()
    assert plant.wait(timeout=30) == 2
    assert "input line 201: expected '<t_next> <m1.vin>' with t_next > 0.4" in plant.stderr.read()
    # a sample the integrator cannot start (1e300 V: its Newton step overflows) after a
    # good one: named, and the state it leaves, the good sample's, is said
    failed = subprocess.run([str(exe)], input="0.002 1.0\n0.004 1e300\n", capture_output=True, text=True)
    assert failed.returncode == 1
    good = failed.stdout.splitlines()[-1]
    assert good.startswith("0.002,")
    assert "input line 2: BDF_INIT_FAILURE: at t = 0.002 s: consistent initialisation failed" in failed.stderr
    assert failed.stderr.splitlines()[-1] == f"motor_inertia: state reached: {good}"
    refused = subprocess.run([str(exe), "inf"], capture_output=True, text=True)
    assert refused.returncode == 2 and "argument 1 ('inf') is not a finite number > 0" in refused.stderr
    data = np.array(rows)
    assert np.allclose(data[:, 0], np.arange(n + 1) * T, rtol=0, atol=1e-15)
    ref = _pi_reference(model)
    err = np.max(np.abs(data[:, 1:] - ref) / np.max(np.abs(ref), axis=0))
    assert err < 2e-8, err  # measured 1.9e-9, as the Python closed loop at rtol 1e-10


def test_the_controller_cannot_write_the_plant_state_and_outputs_are_copies(compiled):
    sim = compiled("motor_inertia")

    def writer(t, state):
        state.x[1] = 100.0
        return [1.0]

    with pytest.raises(SimulationError, match="the controller raised ValueError: assignment destination is read-only"):
        sim.closed_loop(writer, 1e-3, 0.01)
    t_eval = np.linspace(0.0, 0.01, 11)
    res = sim.closed_loop(lambda t, s: [1.0], 1e-3, 0.01, t_eval=t_eval)
    t_eval[:] = -1.0
    assert res.t[0] == 0.0 and res.t[-1] == 0.01


def test_a_t_eval_past_t_end_by_round_off_is_computed(compiled):
    """np.cumsum([0, .1, .1, .1]) ends at 0.30000000000000004: simulate() runs to it; the
    closed loop accepted it and silently dropped the last row (review)."""
    t_eval = np.cumsum([0.0, 0.1, 0.1, 0.1])
    res = compiled("motor_inertia").closed_loop(lambda t, s: [1.0], 0.1, 0.3, t_eval=t_eval)
    assert res.complete and len(res.t) == 4 and res.t[-1] == t_eval[-1]


PLANT_CHECK_C = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "simulate.h"
#include "standalone.h"
extern const emdyn_model EMDYN_MODEL;
/* every heap allocation of the program's own code, counted (ld --wrap) */
static long allocations = 0;
void *__real_malloc(size_t n);
void *__real_calloc(size_t n, size_t size);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { ++allocations; return __real_malloc(n); }
void *__wrap_calloc(size_t n, size_t size) { ++allocations; return __real_calloc(n, size); }
void *__wrap_realloc(void *p, size_t n) { ++allocations; return __real_realloc(p, n); }
#define NMAX 64
#define YMAX 512
int main(void)
{
    const emdyn_model *m = &EMDYN_MODEL;
    double x[NMAX], xd[NMAX], x2[NMAX], xd2[NMAX], atol[NMAX], u[8], y[YMAX], y2[YMAX];
    bdf_options opt;
    char msg[256];
    long k, in_advances = 0, differ = 0, before;
    int i;
    emdyn_plant *plant;
    if (m->nx > NMAX || m->ny > YMAX || m->nu > 8) return 3;
    emdyn_nominal_start(m, 1e-6, 1e-8, x, xd, atol, &opt);
    opt.order_wait = 1;
    memcpy(x2, x, sizeof x);
    memcpy(xd2, xd, sizeof xd);
    plant = emdyn_plant_new(m);
    if (!plant) return 4;
    for (k = 0; k < 200; ++k) {
        double t = 1e-3 * (double)k;
        for (i = 0; i < m->nu; ++i) u[i] = 6.0 * sin(0.05 * (double)k + i);
        before = allocations;
        if (emdyn_plant_advance(plant, NULL, &opt, t, t + 1e-3, u, x, xd, y, NULL, msg, 256)) {
            printf("plant failed: %s\n", msg);
            return 1;
        }
        in_advances += allocations - before;
        if (emdyn_advance(m, NULL, &opt, t, t + 1e-3, u, x2, xd2, y2, NULL, msg, 256)) {
            printf("advance failed: %s\n", msg);
            return 1;
        }
        differ += memcmp(x, x2, sizeof(double) * (size_t)m->nx) != 0 || memcmp(xd, xd2,
                                                                               sizeof(double) * (size_t)m->nx) != 0
                  || memcmp(y, y2, sizeof(double) * (size_t)m->ny) != 0;
    }
    u[0] = NAN;
    i = emdyn_plant_advance(plant, NULL, &opt, 0.2, 0.201, u, x, xd, y, NULL, msg, 256);
    emdyn_plant_free(plant);
    printf("%ld %ld %ld %d %s\n", allocations, in_advances, differ, i, msg);
    return 0;
}
"""


@pytest.mark.parametrize("name", ["robot3", "fourbar"])
def test_the_plant_advances_without_allocating_and_as_emdyn_advance_does(tmp_path, name):
    """emdyn_plant_advance, for a real-time loop: 200 samples of a varying command make no
    heap allocation (malloc, calloc and realloc counted by ld --wrap) and give bitwise the
    states and outputs of emdyn_advance, which allocates each sample (a plant of its own:
    3 blocks; it was 28 on robot3, from the review); the closed loop fourbar takes the
    outputs' multiplier re-solve too.
    A NaN command is BDF_BAD_INPUT naming the input."""
    runtime = ROOT / "emdyn" / "runtime"
    main = tmp_path / "plant_check.c"
    main.write_text(PLANT_CHECK_C)
    exe = tmp_path / "plant_check"
    subprocess.run(["cc", "-O1", "-std=c99", f"-I{runtime}", f"-DEMDYN_MODEL=emdyn_{name}_model",
                    *sorted(str(p) for p in (ROOT / "generated" / name).glob("*.c")),
                    *sorted(str(p) for p in runtime.glob("*.c")), str(main),
                    "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc", "-lm", "-o", str(exe)],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split(maxsplit=4)
    allocations, in_advances, differ, nan_status = (int(v) for v in out[:4])
    assert allocations >= 3 + 200 * 3  # the counter sees the plant's and each emdyn_advance's blocks ...
    assert in_advances == 0  # ... and none in the plant's advances
    assert differ == 0
    assert nan_status == 8 and out[4].startswith("bad input: u[0] (m1.vin) = nan at t = 0.2 s is not finite")


def test_c_plant_refuses_a_line_longer_than_its_buffer(tmp_path):
    """A line past 65535 characters was cut by fgets and each piece taken as a line: a
    sample at 1 V from "12.5" cut after its "1" (review); a NUL byte in a line was said to
    make it too long."""
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / "motor_inertia_hil"
    subprocess.run(["cc", "-O1", "-std=c99", f"-I{runtime}", "-DEMDYN_MODEL=emdyn_motor_inertia_model",
                    *sorted(str(p) for p in (ROOT / "generated" / "motor_inertia").glob("*.c")),
                    *sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "hil_main.c"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True)
    run = subprocess.run([str(exe)], input="0.001 " + " " * 65528 + "12.5\n", capture_output=True, text=True)
    assert run.returncode == 2 and "input line 1 is longer than 65535 characters" in run.stderr, run.stderr
    assert len(run.stdout.splitlines()) == 2  # the header and the start: no sample ran
    # a NUL byte was reported as a line too long (fgets cannot see past it)
    run = subprocess.run([str(exe)], input=b"0.001 12.5\n0.002 1\x002.5\n", capture_output=True)
    assert run.returncode == 2 and b"input line 2 contains a NUL byte; a line is text" in run.stderr, run.stderr
    assert len(run.stdout.splitlines()) == 3  # the first sample ran
    # main.c's "t_end dt" given to the plant were taken as rtol = 3, atol = 0.01 (review)
    for args, message in [(["3", "0.01"], "argument 1 ('3') is rtol, which must be < 1; usage: "),
                          (["1e-6", "1e-8", "x"], "3 arguments, at most 2; usage: ")]:
        run = subprocess.run([str(exe), *args], input="0.001 12.5\n", capture_output=True, text=True)
        assert run.returncode == 2 and message in run.stderr and run.stdout == "", (args, run.stderr)


def test_the_readme_pid_example_does_what_its_comment_says(compiled, monkeypatch):
    """The README's PID block, run as written (its `sim` is robot3's): at 3 s the joints are
    2.4, 2.2 and 0.3 mrad off the target, as its comment says."""
    import re

    text = (ROOT / "README.md").read_text()
    block = re.search(r"```python\n(import numpy as np\n\ntarget, integral = .*?)```", text, re.S).group(1)
    assert "# at 3 s 2.4, 2.2, 0.3 mrad off, still settling" in block
    namespace = {"sim": compiled("robot3"), "emdyn": emdyn}
    monkeypatch.setattr("emdyn.viz.plot_result", lambda *a, **k: None)  # the figure is not the point
    exec(compile(block, "README.md", "exec"), namespace)  # the repository's own text, not user input
    res, target = namespace["res"], namespace["target"]
    off = np.abs(res.x[-1, :3] - target) * 1e3
    np.testing.assert_allclose(off, [2.4, 2.2, 0.3], atol=0.05)
