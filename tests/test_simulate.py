"""The compiled C simulator against closed forms, CasADi's IDAS, energy and failures."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

import emdyn
from emdyn.runtime.binding import Instrumentation, IntegratorOptions

from conftest import SPECS
from test_model_physics import motor_inertia_closed_form


def test_motor_inertia_against_closed_form(compiled):
    sim = compiled("motor_inertia")
    t = np.linspace(0, 0.5, 51)
    ref = np.array([motor_inertia_closed_form(sim.model, tk)[0] for tk in t])
    errors = {}
    for rtol in (1e-4, 1e-6, 1e-8):
        res = sim.simulate(0.5, t_eval=t, rtol=rtol, atol=rtol * 1e-2)
        x = np.column_stack([res["shaft.q"], res["shaft.qd"], res["m1.i"]])
        errors[rtol] = np.max(np.abs(x - ref) / np.max(np.abs(ref), axis=0))
    assert errors[1e-8] < 1e-6, errors
    # the error falls with the tolerance: at least 10x per 100x in rtol
    assert errors[1e-6] < errors[1e-4] / 10 and errors[1e-8] < errors[1e-6] / 10, errors


def _idas_reference(model, t_grid):
    """CasADi IDAS on the model's own residual, segment by segment between the input
    steps (x' = z, 0 = F(t, x, z, p, u)), at tight tolerance; z (accelerations and
    current rates) is kept out of its error test, as for emdyn."""
    n = len(model.states)
    t, x, z = ca.SX.sym("t"), ca.SX.sym("x", n), ca.SX.sym("z", n)
    u = ca.SX.sym("u", len(model.inputs))
    p = model.parameter_vector()
    F = model.residual(t, x, z, p, u)
    x0, xd0 = model.initial_state()
    out = [x0]
    edges = [0.0, *model.breakpoints(t_grid[-1]), t_grid[-1]]
    xs, zs = x0, xd0
    for a, b in zip(edges, edges[1:]):
        pts = [tk for tk in t_grid if a < tk <= b]
        uval = model.input_values(0.5 * (a + b))
        integ = ca.integrator("ref", "idas", {"t": t, "x": x, "z": z, "p": u, "ode": z, "alg": F}, a, pts,
                              {"abstol": 1e-12, "reltol": 1e-11, "max_num_steps": 200000,
                               "suppress_algebraic": True})
        sol = integ(x0=xs, z0=zs, p=uval)
        xf = np.array(sol["xf"])
        out += [xf[:, k] for k in range(xf.shape[1])]
        xs = xf[:, -1]
        zs = np.array(sol["zf"])[:, -1]
    return np.array(out)


def test_robot3_against_casadi_idas(compiled):
    sim = compiled("robot3")
    t = np.linspace(0, 3, 31)
    ref = _idas_reference(sim.model, t)
    res = sim.simulate(3.0, t_eval=t, rtol=1e-10, atol=1e-12)
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1e-3)
    err = np.max(np.abs(res.x - ref) / scale)
    assert err < 1e-6, err  # the agreement
    # measured 2.4e-9: an error test 20x too lax (error weights scaled) gives ~5e-8
    assert err < 1e-8, err


def test_robot3_is_stiff_and_the_step_budget_shows_it(compiled):
    """The driver's current loop: La / (Ra + R1 + A R1) = 14.9 us against seconds of motion.

    An explicit Runge-Kutta method is stable only for h |lambda| < ~2.8, i.e. needs
    > t_end / (2.8 tau) steps; BDF must take at most a tenth of that."""
    sim = compiled("robot3")
    m = sim.model.spec.motors[0]
    tau = m.La / (m.Ra + m.driver.sense_resistance * (1 + m.driver.gain))
    assert 14e-6 < tau < 16e-6
    explicit_min_steps = 3.0 / (2.8 * tau)
    res = sim.simulate(3.0, rtol=1e-6)
    assert res.solver.stats["steps"] < explicit_min_steps / 10, (res.solver.stats, explicit_min_steps)


def _stored_energy(res):
    """Kinetic + potential + magnetic energy [J] at the output times."""
    return res["energy.kinetic"] + res["energy.potential"] + res["energy.magnetic"]


def _net_power(res, model):
    """The motors' input power less every loss [W]: the rate of the stored energy."""
    power = sum(res[f"{m.name}.power"] - res[f"{m.name}.loss_resistive"] - res[f"{m.name}.loss_mechanical"]
                - res[f"{m.name}.emf_mismatch"] for m in model.spec.motors)
    return power - sum(res[f"{f.name}.loss"] for f in model.spec.force_elements)


def _energy_residual(res, model):
    e, power = _stored_energy(res), _net_power(res, model)
    # Simpson's rule (4th order on the non-uniform grid): the trapezoid's h^2/(12 tau^2)
    # error on the 15.7 ms current transient of a voltage-driven BE343J would be 1e-6
    work = cumulative_simpson(power, x=res.t, initial=0.0)
    scale = np.trapezoid(np.abs(power), res.t) + np.max(np.abs(e - e[0]))
    return np.max(np.abs((e - e[0]) - work)) / scale


@pytest.mark.parametrize("name, t_end", [("pendulum", 4.0), ("robot3", 3.0)])
def test_energy_balance_over_a_run(compiled, name, t_end):
    """Energy change = work of the motors' net power, integrated over the whole run.

    Output times are clustered after each input step (the 15 us current transient) so
    that the trapezoidal quadrature of the power is far more accurate than rtol."""
    sim = compiled(name)
    rtol = 1e-7
    knots = [0.0, *sim.model.breakpoints(t_end)]
    t = np.unique(np.concatenate([k + np.geomspace(1e-8, 1e-2, 400) for k in knots]
                                 + [np.linspace(0.0, t_end, 40001)]))
    t = t[t <= t_end]
    res = sim.simulate(t_end, t_eval=t, rtol=rtol, atol=1e-10)
    residual = _energy_residual(res, sim.model)
    assert residual < 100 * rtol  # the bound
    assert residual < 10 * rtol, residual  # measured 0.26 rtol (pendulum), 2.4 rtol (robot3)


def test_parameter_and_input_overrides_never_recompile(compiled, monkeypatch):
    sim = compiled("robot3")
    import subprocess

    def no_compiler(*args, **kwargs):
        raise AssertionError(f"a compiler ran: {args}")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    base = sim.simulate(1.0, rtol=1e-6)
    geared = sim.simulate(1.0, rtol=1e-6, params={"m2.gear": 150})
    driven = sim.simulate(1.0, rtol=1e-6, inputs={"m2": "0.1*sin(2*pi*t)"})
    assert abs(geared["j2.q"][-1] - base["j2.q"][-1]) > 1e-3
    assert abs(driven["j2.q"][-1] - base["j2.q"][-1]) > 1e-3
    np.testing.assert_allclose(driven["m2.vin"], 0.1 * np.sin(2 * np.pi * driven.t), atol=1e-15)


def test_cache_hit_runs_no_compiler(compiled, monkeypatch):
    compiled("pendulum")  # make sure it is in the session cache
    import subprocess

    calls = []
    real = subprocess.run

    def spy(cmd, *args, **kwargs):
        calls.append(cmd)
        return real(cmd, *args, **kwargs)

    monkeypatch.setattr(subprocess, "run", spy)
    sim = emdyn.compile(emdyn.load(SPECS / "pendulum.yaml"))
    assert sim.build.cache_hit
    # only identity probes of the compiler (--version / -dumpmachine), never a build
    assert all(any(flag in c for flag in ("--version", "-dumpmachine")) for c in calls), calls


def test_cache_hit_generates_no_c_and_a_changed_spec_misses(compiled, monkeypatch, write_spec):
    """The model library is keyed by what its C is made from (emdyn's code, the spec, the
    model's numbers): a hit emits no C (Talos: ~5 ms instead of seconds), the C is made
    when asked for and is the C a miss compiles; one changed number of the spec misses."""
    from emdyn.codegen import build as codegen_build
    from emdyn.codegen import emit

    first = compiled("pendulum")
    made = emit.generate(first.model.dae)
    real = emit.generate

    def forbidden(dae):
        raise AssertionError("a cache hit generated C")

    monkeypatch.setattr(codegen_build, "generate", forbidden)
    sim = emdyn.compile(emdyn.load(SPECS / "pendulum.yaml"))
    assert sim.build.cache_hit and sim.build.key == first.build.key
    monkeypatch.setattr(codegen_build, "generate", real)
    assert sim.generated.files == made.files
    np.testing.assert_array_equal(sim.simulate(1.0).x, first.simulate(1.0).x)
    text = (SPECS / "pendulum.yaml").read_text()
    assert "mass: 1 kg" in text
    changed = emdyn.compile(emdyn.load(write_spec(text.replace("mass: 1 kg", "mass: 1.0000001 kg"), name="p.yaml")))
    assert not changed.build.cache_hit and changed.build.key != first.build.key


def test_newton_failure_reports_time_reason_and_partial_result(write_spec):
    """V_in = 1/(1 - t): the drive blows up at t = 1 s; the run must stop there and keep
    what it computed."""
    spec = (SPECS / "pendulum.yaml").read_text().replace(
        "input: {type: sine, amplitude: 20 V, frequency: 0.5 Hz}", 'input: "1e4/(1-t)"')
    sim = emdyn.compile(emdyn.load(write_spec(spec)))
    with pytest.raises(emdyn.SimulationError) as info:
        sim.simulate(2.0, dt=0.01)
    err = info.value
    assert 0.9 < err.t <= 1.0 + 1e-9, err.t
    # the step size collapses against the pole: the round-off floor of h at t = 1 s
    assert err.reason.startswith("BDF_STEP_TOO_SMALL: at t = 1 s: step size |h|"), err.reason
    assert str(err).startswith(f"simulation of '{sim.model.name}' failed: {err.reason}")
    part = err.result
    assert part is not None and not part.complete and 0.9 <= part.t[-1] <= 1.0 and len(part.t) > 80
    assert np.all(np.isfinite(part["pivot.q"]))


def test_singular_mass_matrix_fails_at_start(write_spec):
    # a point mass on the axis of its joint: it has mass (so the spec check cannot tell that
    # the joint moves no inertia) and the mass matrix is zero
    spec = """
format: emdyn/1
bodies:
  bead: {mass: 1, inertia: {xx: 0, yy: 0, zz: 0}}
joints:
  spin: {type: revolute, parent: world, child: bead, axis: [0, 0, 1]}
force_elements:
  twist: {type: spring_damper, joint: spin, stiffness: 1, rest: 0.5}
"""
    model = emdyn.load(write_spec(spec))
    with pytest.raises(emdyn.EmdynError, match=r"do not determine the rates of spin\.qd"):
        model.initial_state()
    sim = emdyn.compile(model)
    with pytest.raises(emdyn.SimulationError) as info:
        sim.simulate(1.0)
    assert info.value.t == 0.0 and info.value.reason.split(":")[0] in ("BDF_INIT_FAILURE", "BDF_SINGULAR")
    assert len(info.value.result.t) == 0


def test_result_contract(compiled, tmp_path):
    res = compiled("robot3").simulate(0.5, dt=0.05)
    assert res.t[0] == 0 and res.t[-1] == pytest.approx(0.5) and len(res.t) == 11
    for name in ("j1.q", "j1.qd", "j1.torque", "m1.i", "m1.v", "m1.vin", "m1.torque", "m1.power",
                 "tip.x", "tip.y", "tip.z", "energy.kinetic", "energy.potential", "energy.magnetic"):
        assert res[name].shape == res.t.shape
    assert res.unit("m1.i") == "A" and res.unit("tip.x") == "m"
    with pytest.raises(KeyError, match="did you mean"):
        res["m1.ii"]
    assert res.to_csv(tmp_path / "r.csv") is None
    text = (tmp_path / "r.csv").read_text()
    assert res.to_csv() == text
    header = text.splitlines()[0].split(",")
    assert header[0] == "t" and header[1:] == list(res.output_names)
    data = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(data[:, 0], res.t)
    res.to_npz(tmp_path / "r.npz")
    assert np.load(tmp_path / "r.npz")["y"].shape == res.y.shape
    # the ideal run of the same spec starts from the same state
    ideal = compiled("robot3", "ideal").simulate(0.5, dt=0.05)
    np.testing.assert_array_equal(ideal["j1.q"][0], res["j1.q"][0])
    np.testing.assert_allclose(ideal["m1.torque"][1:], 0.5, rtol=1e-12)



def test_lazy_outputs_equal_the_outputs_computed_during_the_run(compiled):
    """simulate() returns states only; Result.y runs emdyn_outputs on first read. It must
    give the same numbers as outputs evaluated inside the C run, including the left
    limit of the inputs at an interior breakpoint (robot3's voltage steps at 1 s and 2 s)."""
    sim = compiled("robot3")
    t_eval = np.array([0.0, 0.3, 1.0, 1.5, 2.0, 2.7, 3.0])
    res = sim.simulate(3.0, t_eval=t_eval)
    assert res._y is None  # nothing evaluated yet
    model = sim.model
    signals = sim._signals(None)
    tstops = sorted({b for s in signals for b in s.breakpoints(window=(0.0, 3.0)) if 0.0 < b < 3.0})
    assert 1.0 in tstops and 2.0 in tstops
    eager = sim._lib.run(p=model.parameter_vector(None), signals=signals, t0=0.0, x0=model.default_x0(),
                         xd0=np.zeros(len(model.states)), t_out=t_eval, tstops=tstops,
                         options=IntegratorOptions(rtol=1e-6, atol=1e-8), ny=len(model.output_names), outputs=True)
    np.testing.assert_array_equal(res.x, eager.x)
    np.testing.assert_array_equal(res.y, eager.y)
    # at the breakpoint the driver input is the value before the step
    vin = res["m1.vin"]
    i1 = list(t_eval).index(1.0)
    assert model.inputs[0].name == "m1.vin"
    assert vin[i1] == signals[0].value(1.0, -1) != signals[0].value(1.0, 1)
    with pytest.raises(AttributeError, match="read-only"):
        res.t = None


def test_lazy_and_eager_outputs_agree_on_a_loop_model(compiled):
    """With index-2 variables (a four-bar's multipliers) both output paths re-solve the
    multipliers from q, v before evaluating the outputs (simulate.c, outputs_pass): the
    same numbers either way, and close to the integrator's own values away from restarts."""
    sim = compiled("fourbar")
    model = sim.model
    t_eval = np.linspace(0.0, 1.0, 51)
    res = sim.simulate(1.0, t_eval=t_eval, rtol=1e-8, atol=1e-10)
    signals = sim._signals(None)
    tstops = sorted({b for s in signals for b in s.breakpoints(window=(0.0, 1.0)) if 0.0 < b < 1.0})
    eager = sim._lib.run(p=model.parameter_vector(None), signals=signals, t0=0.0, x0=model.default_x0(),
                         xd0=np.zeros(len(model.states)), t_out=t_eval, tstops=tstops,
                         options=IntegratorOptions(rtol=1e-8, atol=1e-10, constraint_tol=1e-11),
                         ny=len(model.output_names), outputs=True)
    np.testing.assert_array_equal(res.x, eager.x)
    np.testing.assert_array_equal(res.y, eager.y)
    lam = [n for n in model.output_names if ".lambda." in n]
    assert lam
    for name in lam:
        column = model.state_names.index(name)
        scale = np.max(np.abs(res[name]))
        assert np.max(np.abs(res[name] - res.x[:, column])) < 1e-3 * scale


def test_reused_call_structs_survive_threads_and_reentry(compiled):
    """The binding refills one set of ctypes structs per thread (binding._CallFrame).
    Runs in other threads, and a run started from inside another run's progress
    callback, must leave every run's options alone: the same numbers as alone."""
    import threading

    sim = compiled("robot3")
    tight = sim.simulate(1.0, dt=0.05, rtol=1e-9, atol=1e-11)
    loose = sim.simulate(1.0, dt=0.05, rtol=1e-4, atol=1e-6)
    assert tight.solver.stats["steps"] > loose.solver.stats["steps"]

    got = {}

    def worker(key, rtol, atol):
        for _ in range(5):
            got[key] = sim.simulate(1.0, dt=0.05, rtol=rtol, atol=atol)

    threads = [threading.Thread(target=worker, args=(k, r, a))
               for k, r, a in (("tight", 1e-9, 1e-11), ("loose", 1e-4, 1e-6))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    np.testing.assert_array_equal(got["tight"].x, tight.x)
    np.testing.assert_array_equal(got["loose"].x, loose.x)
    assert got["tight"].solver.stats == tight.solver.stats

    model, inner = sim.model, []

    def progress(t):  # a loose run inside the tight run, on the same thread
        if not inner:
            inner.append(sim.simulate(1.0, dt=0.05, rtol=1e-4, atol=1e-6, max_steps=5000))

    outer = sim._lib.run(p=model.parameter_vector(None), signals=sim._signals(None), t0=0.0,
                         x0=model.default_x0(), xd0=np.zeros(len(model.states)), t_out=tight.t, tstops=[],
                         options=IntegratorOptions(rtol=1e-9, atol=1e-11, max_steps=4 * tight.solver.stats["steps"]),
                         hooks=Instrumentation(progress=progress, progress_interval=0.1))  # fails if options are lost
    assert inner and outer.status == 0
    np.testing.assert_array_equal(outer.x, tight.x)
    assert outer.stats == tight.solver.stats
    np.testing.assert_array_equal(inner[0].x, loose.x)


def test_bad_arguments_are_clear(compiled):
    sim = compiled("robot3")
    with pytest.raises(ValueError, match="`t_end` must be a finite number > 0"):
        sim.simulate(0.0)
    with pytest.raises(KeyError, match="unknown input 'm9'"):
        sim.simulate(1.0, inputs={"m9": 1.0})
    with pytest.raises(KeyError, match="did you mean"):
        sim.simulate(1.0, params={"motors.m1.gearr": 1.0})
    with pytest.raises(ValueError, match="`x0` must have 9 entries"):
        sim.simulate(1.0, x0=[0.0])
    with pytest.raises(ValueError, match=r"`t_eval` runs to 2.0 s, past `t_end` = 1.0 s"):
        sim.simulate(1.0, t_eval=np.linspace(0.0, 2.0, 5))
    with pytest.raises(ValueError, match="`t_eval` is empty"):
        sim.simulate(1.0, t_eval=[])


def test_packed_struct_layouts_match_the_ctypes_mirrors():
    """The binding fills BdfOptions and Hooks with one struct.pack_into each and reads
    BdfStats with one unpack (binding._OPTIONS_LAYOUT...): a field out of order would hand
    the C wrong options without any error, so every field is written one way and read
    back the other."""
    import ctypes as C

    from emdyn.runtime import binding as B

    for layout, mirror in ((B._OPTIONS_LAYOUT, B.BdfOptions), (B._STATS_LAYOUT, B.BdfStats),
                           (B._HOOKS_LAYOUT, B.Hooks)):
        assert layout.struct.size == C.sizeof(mirror), mirror.__name__
        assert layout.names == tuple(name for name, _ in mirror._fields_)
        # distinct values per field, of the field's type (pointers as addresses)
        values = {name: 1.5 + k if ctype is C.c_double else 1000 + k
                  for k, (name, ctype) in enumerate(mirror._fields_)}
        struct_ = mirror()
        layout.pack_into(struct_, values)
        for name, value in values.items():
            assert getattr(struct_, name) == value, (mirror.__name__, name)
        assert layout.unpack(struct_) == values, mirror.__name__


def test_arrays_changed_in_place_between_runs_are_read_again(compiled):
    """No address of a user's array outlives a call: values changed in place, and data
    moved by ``resize`` (which needs no other reference to the array), are read afresh."""
    sim = compiled("robot3")
    t = np.linspace(0.0, 1.0, 11).copy()  # owns its data (resize below)
    first = sim.simulate(1.0, t_eval=t)
    t[:] = np.linspace(0.0, 0.5, 11)  # the same object, other times
    again = sim.simulate(1.0, t_eval=t)
    fresh = sim.simulate(1.0, t_eval=t.copy())
    np.testing.assert_array_equal(again.t, fresh.t)
    np.testing.assert_array_equal(again.x, fresh.x)
    assert not np.array_equal(again.x, first.x)
    del first, again, fresh
    t.resize(4_000_000, refcheck=False)  # the data moves; the old block is freed
    t.resize(11, refcheck=False)
    t[:] = np.linspace(0.0, 0.25, 11)
    moved = sim.simulate(1.0, t_eval=t)
    np.testing.assert_array_equal(moved.x, sim.simulate(1.0, t_eval=t.copy()).x)
    # a list is converted each time
    listed = sim.simulate(1.0, t_eval=list(t))
    np.testing.assert_array_equal(listed.x, moved.x)


def test_arrays_whose_dtype_or_shape_changed_in_place_are_converted_again(compiled):
    """numpy allows ``a.dtype = ...`` and ``a.shape = ...`` on the same object."""
    sim = compiled("robot3")
    t = np.linspace(0.0, 1.0, 12)
    base = sim.simulate(1.0, t_eval=t)
    t.shape = (3, 4)  # the same times, as a 2-D array: flattened
    np.testing.assert_array_equal(sim.simulate(1.0, t_eval=t).x, base.x)
    t.shape = (12,)
    t.dtype = np.int64  # the bits of the doubles as integers: converted, then out of range
    with pytest.raises(ValueError, match="past `t_end`"):
        sim.simulate(1.0, t_eval=t)
    as_float32 = np.linspace(0.0, 1.0, 12).astype(np.float32)
    np.testing.assert_allclose(sim.simulate(1.0, t_eval=as_float32).t, as_float32.astype(float))


def test_solver_info_of_run_is_the_constructed_object():
    from dataclasses import FrozenInstanceError

    from emdyn.sim.result import SolverInfo

    args = ("BDF_SUCCESS", "", 1e-6, (1e-8, 1e-8), {"steps": 3}, 0.25, 0.5)
    fast, made = SolverInfo.of_run(*args), SolverInfo(*args)
    assert fast == made and repr(fast) == repr(made)
    with pytest.raises(FrozenInstanceError):
        fast.rtol = 1.0


def test_step_options_reach_the_integrator(compiled):
    """Each option of simulate() lands in its own field of the C options (packed in one
    call by the binding): its effect shows in the counters."""
    sim = compiled("robot3")
    free = sim.simulate(1.0, dt=0.1)
    capped = sim.simulate(1.0, dt=0.1, max_step=1e-3)
    assert capped.solver.stats["h_last"] <= 1e-3 < free.solver.stats["h_last"]
    assert capped.solver.stats["steps"] >= 1000 > free.solver.stats["steps"]
    assert free.solver.stats["order_last"] > 2
    assert sim.simulate(1.0, dt=0.1, max_order=2).solver.stats["order_last"] <= 2
    with pytest.raises(emdyn.SimulationError, match="BDF_TOO_MUCH_WORK") as failed:
        sim.simulate(1.0, dt=0.1, max_steps=25)
    assert failed.value.result.solver.stats["steps"] == 25
    with pytest.raises(emdyn.SimulationError, match="BDF_STEP_TOO_SMALL|BDF_ERR_TEST_FAILURE"):
        sim.simulate(1.0, dt=0.1, min_step=0.05, first_step=0.05)
    # the first step is taken with first_step (automatic: ~2.5e-11 s, the electrical transient)
    for h0 in (1e-12, 5e-12):
        with pytest.raises(emdyn.SimulationError, match="BDF_TOO_MUCH_WORK") as one:
            sim.simulate(1.0, dt=0.1, first_step=h0, max_steps=1)
        assert one.value.result.solver.stats["h_last"] == h0


def test_bad_option_types_name_the_option(compiled):
    sim = compiled("robot3")
    with pytest.raises(TypeError, match="`max_order` must be an integer, got 5.0"):
        sim.simulate(0.1, max_order=5.0)
    with pytest.raises(TypeError, match="`rtol` must be a number, got None"):
        sim.simulate(0.1, rtol=None)
    with pytest.raises(TypeError, match="`max_step` must be a number"):
        sim.simulate(0.1, max_step="1e-3")
    with pytest.raises(ValueError, match=r"`max_steps` = 10{20} is out of range"):
        sim.simulate(0.1, max_steps=10**20)


def test_result_times_are_not_a_view_of_the_callers_array(compiled):
    sim = compiled("robot3")
    t = np.linspace(0.0, 1.0, 11)
    res = sim.simulate(1.0, t_eval=t)
    t[:] = -1.0  # the caller reuses its buffer
    np.testing.assert_array_equal(res.t, np.linspace(0.0, 1.0, 11))


def test_output_grid_ends_at_t_end():
    from emdyn.sim.simulator import output_grid

    np.testing.assert_allclose(output_grid(3.0, 0.7), [0.0, 0.7, 1.4, 2.1, 2.8, 3.0], rtol=0, atol=1e-15)
    assert len(output_grid(3.0, 0.01)) == 301 and output_grid(3.0, 0.01)[-1] == 3.0
    np.testing.assert_array_equal(output_grid(1.0, 5.0), [0.0, 1.0])  # dt past t_end: both ends


def test_parameter_overrides_pass_the_spec_checks(compiled):
    """A gear of 0 or a negative inductance is refused in a spec; as an override too."""
    sim = compiled("robot3")
    with pytest.raises(ValueError, match=r"parameter 'motors.m1.gear' = 0.0: must be non-zero, as in the spec"):
        sim.simulate(0.1, params={"m1.gear": 0.0})
    with pytest.raises(ValueError, match=r"'motors.m3.Ra' = -1.0 ohm: must be > 0"):
        sim.simulate(0.1, params={"motors.m3.Ra": -1.0})
    with pytest.raises(ValueError, match="must be finite"):
        sim.simulate(0.1, params={"bodies.link2.mass": float("nan")})
    # La = 0 is a valid spec, but this model was built with the current as a state
    with pytest.raises(ValueError, match=r"'motors.m1.La' = 0.0 H: must stay > 0: the model was built"):
        sim.simulate(0.1, params={"motors.m1.La": 0.0})
    assert sim.simulate(0.1, params={"motors.m1.La": 2e-3, "bodies.link2.mass": 0.0}).complete


def test_body_overrides_are_checked_and_a_shape_keeps_its_inertia():
    """A body's mass and inertia overrides are checked as a whole, as the spec's tensor is:
    a negative moment used to run (pendulum kinetic energy down to -0.93 J). And a shape
    body's inertia follows an overridden mass: the uniform rod's m L^2 / 3 about the pivot
    (it stayed at the nominal mass's), so its small-oscillation frequency does not depend on m."""
    model = emdyn.load(SPECS / "pendulum.yaml")
    with pytest.raises(ValueError, match=r"parameters of 'bodies.rod' after the overrides: inertia must be positive "
                                         r"semidefinite; principal moments \[-0.5, 0, 0.0208333\] kg\*m\^2"):
        model.parameter_vector({"bodies.rod.inertia.zz": -0.5})
    with pytest.raises(ValueError, match="violate the triangle inequality"):
        model.parameter_vector({"rod.inertia.xx": 0.0, "rod.inertia.yy": 0.0, "rod.inertia.zz": 5.0})
    length = 0.5
    for mass in (1.0, 2.0, 3.5):
        M = model.mass_matrix(np.zeros(1), params={"bodies.rod.mass": mass})
        np.testing.assert_allclose(M, [[mass * length**2 / 3]], rtol=1e-12)
    # an inertia given with the override is taken as given (a thin rod along y: xx = zz)
    M = model.mass_matrix(np.zeros(1), params={"bodies.rod.mass": 2.0, "rod.inertia.xx": 0.05, "rod.inertia.zz": 0.05})
    np.testing.assert_allclose(M, [[0.05 + 2.0 * (length / 2) ** 2]], rtol=1e-12)


@pytest.mark.parametrize("error", [RuntimeError("callback bug"), KeyboardInterrupt()])
def test_an_exception_in_the_progress_callback_stops_the_run_and_is_raised(compiled, error):
    """ctypes only prints an exception raised in a C callback and goes on; the run must
    stop at that report and the exception (Ctrl-C too) reach the caller."""
    sim = compiled("robot3")
    model, seen = sim.model, []

    def progress(t):
        seen.append(t)
        if len(seen) == 2:
            raise error

    with pytest.raises(type(error)):
        sim._lib.run(p=model.parameter_vector(None), signals=sim._signals(None), t0=0.0, x0=model.default_x0(),
                     xd0=np.zeros(len(model.states)), t_out=np.linspace(0.0, 3.0, 31), tstops=[1.0, 2.0],
                     options=IntegratorOptions(rtol=1e-6, atol=1e-8),
                     hooks=Instrumentation(progress=progress, progress_interval=0.1))
    assert len(seen) == 2 and seen[1] < 0.5  # stopped at the raising report, not run to the end
    after = sim.simulate(1.0, dt=0.1)  # the thread's call frame is clean again
    np.testing.assert_array_equal(after.x, sim.simulate(1.0, dt=0.1).x)


def test_ctrl_c_stops_a_long_run_without_a_terminal(compiled, monkeypatch):
    """A real SIGINT, with no progress line (stderr is not a terminal here): the C catches
    it for the run's length and stops after the current step; KeyboardInterrupt follows.
    (Python's own handler would raise it at the entry of a ctypes callback, where ctypes
    prints and drops it.)"""
    import os
    import signal
    import threading
    import time

    import emdyn.sim.simulator as simulate_module

    monkeypatch.setattr(simulate_module, "PROGRESS_AFTER", 0.05)
    # a process started in the background by a shell ignores SIGINT, and so does the C then
    # (a process that ignores SIGINT goes on ignoring it): Python's own handler for this test
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    sim = compiled("robot3")
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):  # a run of ~5 s uninterrupted
            sim.simulate(20000.0, dt=10.0, inputs={"m1": "5*sin(20*t)"}, rtol=1e-8, max_steps=10**8,
                         progress=False)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.monotonic() - started < 2.0
    assert sim.simulate(0.5, dt=0.1).complete  # and the next run is normal


def test_a_broken_stderr_does_not_stop_a_run(compiled, monkeypatch):
    import emdyn.sim.simulator as simulate_module

    class Closed:
        def write(self, text):
            raise OSError(32, "Broken pipe")

        def flush(self):
            raise OSError(32, "Broken pipe")

        def isatty(self):
            return True

    monkeypatch.setattr(simulate_module, "PROGRESS_AFTER", 0.0)
    monkeypatch.setattr(simulate_module.sys, "stderr", Closed())
    sim = compiled("robot3")
    res = sim.simulate(1.0, dt=0.1, progress=True)
    assert res.complete


def test_arguments_the_c_refuses_are_value_errors(compiled):
    """Caller mistakes the C checks (bdf.c check_input) start no run: ValueError with
    the C's reason, not a SimulationError with an empty partial result."""
    sim = compiled("robot3")
    with pytest.raises(ValueError, match=r"not started: bad input: rtol = 0 must be in \(0, 1\)"):
        sim.simulate(0.1, rtol=0.0)
    with pytest.raises(ValueError, match=r"bad input: rtol = 3 must be in \(0, 1\)"):
        sim.simulate(0.1, rtol=3.0)  # t_end typed for rtol
    with pytest.raises(ValueError, match=r"bad input: atol\[0\] = -1e-08 must be finite and > 0"):
        sim.simulate(0.1, atol=-1e-8)
    with pytest.raises(ValueError, match=r"`t_eval` must be non-decreasing: t_eval\[2\] = 0.02 < t_eval\[1\] = 0.05"):
        sim.simulate(0.1, t_eval=[0.0, 0.05, 0.02])
    with pytest.raises(ValueError, match="initial x has non-finite entries"):
        sim.simulate(0.1, x0=[np.nan] + [0.0] * 8)
    with pytest.raises(ValueError, match="`t_end` must be a finite number > 0"):
        sim.simulate(float("inf"))


def test_runtime_entry_points_refuse_what_they_cannot_run(compiled, tmp_path):
    """From a review of the C runtime: a NaN or negative constraint_tol switched the
    closure tolerance off silently; a first scaled Newton step that is not finite was
    reported as 'did not converge in 20 iterations'; emdyn_outputs without xd, and
    emdyn_simulate_ex without opt or n_done, crashed; a progress interval below the
    spacing of doubles near t hung the run."""
    import ctypes

    fourbar = compiled("fourbar")
    for bad in (float("nan"), -1.0):
        with pytest.raises(ValueError, match=r"`constraint_tol` must be a finite number >= 0"):
            fourbar.simulate(0.1, constraint_tol=bad)
    with pytest.raises(emdyn.SimulationError, match=r"scaled Newton step is not finite in iteration 0"):
        compiled("robot3").simulate(0.1, rtol=1e-300, atol=1e-300)
    lib = compiled("robot3")._lib
    t = np.zeros(1)
    x = np.zeros(9)
    y = np.zeros(45)
    assert lib._outputs(lib.descriptor, None, None, None, 0.0, -1, 1, t.ctypes.data, x.ctypes.data, x.ctypes.data,
                        y.ctypes.data) == -1  # opt NULL (group -1: all outputs)
    from emdyn.runtime.binding import BdfOptions
    atol = np.full(9, 1e-8)
    opts = BdfOptions(rtol=1e-6, atol=atol.ctypes.data, max_order=5, max_steps=1000)
    assert lib._outputs(lib.descriptor, None, None, ctypes.addressof(opts), 0.0, -1, 1, t.ctypes.data, x.ctypes.data,
                        None, y.ctypes.data) == -1  # xd NULL
    msg = ctypes.create_string_buffer(256)
    status = lib._simulate(lib.descriptor, None, None, None, 0.0, x.ctypes.data, x.ctypes.data, 1, t.ctypes.data,
                           None, None, None, None, None, ctypes.addressof(msg), 256, None)
    assert status == 8 and msg.value == b"bad input: m or opt is NULL"
    # a progress interval of 1e-300 s: one report per step, and the run ends (in a child
    # process, so that a hang fails the test instead of stopping the suite)
    script = tmp_path / "progress.py"
    script.write_text(
        "import numpy as np, emdyn\n"
        f"sim = emdyn.compile(emdyn.load({str(SPECS / 'robot3.yaml')!r}))\n"
        "calls = []\n"
        "from emdyn.runtime.binding import Instrumentation, IntegratorOptions\n"
        "run = sim._lib.run(p=sim._p_nominal, signals=sim._nominal_signals, t0=0.0, x0=sim._x0_nominal,\n"
        "                   xd0=sim._xd0_guess, t_out=np.array([0.0, 0.05]), tstops=(),\n"
        "                   options=IntegratorOptions(rtol=1e-6, atol=1e-8),\n"
        "                   hooks=Instrumentation(progress=calls.append, progress_interval=1e-300))\n"
        "print(run.status, len(calls), run.stats['steps'])\n")
    import subprocess
    import sys
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=True)
    status, calls, steps = (int(v) for v in out.stdout.split())
    assert status == 0 and 0 < calls <= steps


def test_unknown_signal_names_get_the_nearest_names(compiled, tmp_path):
    from emdyn.viz import plot_result

    res = compiled("robot3").simulate(0.1, dt=0.01)
    for read in (lambda: res["m1.torqe"], lambda: res.unit("m1.torqe"),
                 lambda: plot_result(res, ["j2.q", "m1.torqe"], path=tmp_path / "x.png")):
        with pytest.raises(KeyError, match=r"no signal 'm1.torqe' in the result of 'robot3'; did you mean 'm1.torque'"):
            read()
    plot_result(res, "m1.i", path=tmp_path / "one.png")  # one name as a string
    assert (tmp_path / "one.png").stat().st_size > 0


def test_a_plot_of_named_signals_gives_each_unit_its_own_axis(compiled):
    import matplotlib.pyplot as plt

    from emdyn.viz import plot_result

    res = compiled("robot3").simulate(0.1, dt=0.01)
    fig = plot_result(res, ["j2.q", "m2.i", "m2.torque", "j3.q"])
    labels = [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]
    assert labels == ["[rad]", "[A]", "[N*m]"], labels
    plt.close(fig)


def test_results_pickle_and_copy_with_their_outputs(compiled):
    import copy
    import pickle

    res = compiled("robot3").simulate(0.2, dt=0.01)
    for other in (pickle.loads(pickle.dumps(res)), copy.copy(res), copy.deepcopy(res)):
        np.testing.assert_array_equal(other.x, res.x)
        np.testing.assert_array_equal(other["m1.torque"], res["m1.torque"])
        assert other.solver == res.solver and other.names == res.names and other.complete


def test_an_output_undefined_at_an_output_time_warns_at_the_caller(compiled):
    """(t - 1)/(t - 1) is NaN at t = 1 s only: the integrator never evaluates there, the
    outputs do; the run is complete, and the first read of the outputs warns, at the
    line that read them, naming the outputs and the time."""
    sim = compiled("motor_inertia")
    res = sim.simulate(2.0, 0.5, inputs={"m1": "12*(t - 1)/(t - 1)"})
    assert res.complete
    with pytest.warns(RuntimeWarning, match=r"'m1.vin'.*at t = 1 s") as caught:
        vin = res["m1.vin"]
    assert caught[0].filename == __file__
    assert np.isnan(vin[2]) and np.all(vin[[0, 1, 3, 4]] == 12.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _ = res.y  # once per Result
        _ = sim.simulate(2.0, 0.5).y  # and none when every output is finite


def test_outputs_at_t_end_on_an_input_step_take_the_left_limit(compiled):
    """The state at t_end was integrated with the input before its step there, so the
    outputs at t_end (m1.vin, m1.v) take that side, as at an interior step (fuzzer: they
    took the value after the step at t_end, and before it at the same time mid-run)."""
    from emdyn.electrical import signals as sig

    sim = compiled("pendulum")
    step = sig.step([0.5, 1.0], [3.0, 5.0], 0.0)
    short = sim.simulate(1.0, t_eval=[0.0, 0.5, 1.0], inputs={"m1": step})
    longer = sim.simulate(2.0, t_eval=[0.0, 0.5, 1.0, 2.0], inputs={"m1": step})
    assert list(short["m1.vin"]) == [0.0, 0.0, 3.0]
    assert list(longer["m1.vin"]) == [0.0, 0.0, 3.0, 5.0]
    assert short["m1.v"][-1] == pytest.approx(longer["m1.v"][2], rel=1e-6)


def test_a_step_in_an_expression_acts_at_once_after_the_restart(compiled):
    """An expression's step is the same input as a hold table stepping at the same time:
    the same states right after it and the same outputs on both sides of it. Inside an
    expression a step is taken at t shifted by 2^-32 |t| to one side; past the restart the
    shift pointed back across the breakpoint, so the first steps (~1e-11 s) saw 0 V
    (the current was 3.7e-4 A off at 1000 s + 1 ms, from the review)."""
    from emdyn.electrical import signals as sig

    sim = compiled("motor_inertia")
    t_step = 1000.0
    times = t_step + np.array([-1e-7, 0.0, 1e-7, 1e-5, 1e-3])
    runs = {name: sim.simulate(t_step + 1e-3, t_eval=times, rtol=1e-8, atol=1e-10, inputs={"m1": signal})
            for name, signal in (("expression", f"24*step(t-{t_step})"),
                                 ("table", sig.step([t_step], [24.0], 0.0)))}
    expr, table = runs["expression"], runs["table"]
    assert list(expr["m1.vin"]) == list(table["m1.vin"]) == [0.0, 0.0, 24.0, 24.0, 24.0]  # left limit at it
    assert expr.solver.stats["steps"] == table.solver.stats["steps"]
    np.testing.assert_allclose(expr["m1.i"], table["m1.i"], rtol=1e-12, atol=1e-15)
    assert table["m1.i"][-1] > 0.01  # it moved


def test_a_non_finite_input_is_named_when_the_run_fails(compiled):
    sim = compiled("pendulum")
    with pytest.raises(emdyn.SimulationError, match=r"at t = 0\.5 s.*; the input m1\.vin was nan at t = 0\.5 s") \
            as err:
        sim.simulate(1.0, inputs={"m1": "sqrt(0.5 - t)"})
    assert 0.49 < err.value.result.t[-1] < 0.5  # the output times before it


def test_a_fast_floor_input_compiles_and_a_too_fast_one_is_named(write_spec, compiled):
    """floor(28 t) jumps 100 801 times in the descriptor's hour of listed breakpoints: the
    spec passed `emdyn check` and failed to compile with a ValueError (fuzzer). The
    listing now stops at the horizon that fits; a run needing more restarts than the
    expression can list names its input."""
    from emdyn.codegen.emit import MAX_LISTED_BREAKPOINTS, breakpoint_listing

    spec = (SPECS / "pendulum.yaml").read_text()
    assert "input:" in spec
    text = "\n".join(line if not line.strip().startswith("input:") else line.split("input:")[0]
                     + 'input: "floor(28*t)"' for line in spec.splitlines())
    model = emdyn.load(write_spec(text, "pendulum_floor.yaml"))
    horizon, listed = breakpoint_listing(model.dae)
    assert 100 < horizon < 3600 and 0 < len(listed) <= MAX_LISTED_BREAKPOINTS
    res = emdyn.compile(model).simulate(0.2, rtol=1e-6)
    assert res.solver.stats["restarts"] == 5  # the jumps at k/28 s in (0, 0.2]
    with pytest.raises(ValueError, match=r"input m1\.vin: floor/ceil jumps 1000001 times"):
        compiled("pendulum").simulate(1.0, inputs={"m1": "floor(1e6*t)"})
    # faster than anything listable even over the shortest horizon: none listed (the halving
    # went on for ever, a review found)
    text = text.replace('"floor(28*t)"', '"floor(1e14*t)"')
    assert breakpoint_listing(emdyn.load(write_spec(text, "pendulum_floor.yaml")).dae) == (0.0, ())


def test_a_foreign_signal_type_is_refused(compiled):
    """The C evaluates an encoding unchecked: a Signal subclass whose program named the
    constant 100000000 of one segfaulted the process (fuzzer)."""
    from emdyn.electrical import signals as sig

    class Handmade(sig.Signal):
        def encode(self):
            return sig._encoded(kind=1, n_ops=2, ops=[0, 100000000], consts=[1.0], max_stack=2)

    with pytest.raises(TypeError, match="an input signal must be one of emdyn's .* got a Handmade"):
        compiled("pendulum").simulate(0.1, inputs={"m1": Handmade()})
    with pytest.raises(TypeError, match="an input is a Signal, a number, .* got bool"):
        compiled("pendulum").simulate(0.1, inputs={"m1": True})  # was a 1 V constant


def test_result_indexing_by_time_lists_and_the_units_of_derivatives(compiled):
    sim = compiled("robot3")
    res = sim.simulate(0.01, dt=0.005)
    np.testing.assert_array_equal(res["t"], res.t)
    both = res[["m1.i", "j2.q"]]
    assert both.shape == (3, 2) and np.array_equal(both[:, 1], res["j2.q"])
    assert (res.unit("t"), res.unit("der(j1.q)"), res.unit("der(j1.qd)"), res.unit("der(m1.i)")) == \
        ("s", "rad/s", "rad/s^2", "A/s")
    with pytest.raises(TypeError, match=r"a Result is indexed by signal name, result\['m1.i'\], or a list of names, "
                                        r"not by slice"):
        res[0:2]


def test_reading_a_state_signal_evaluates_no_output(compiled):
    """A loop-free model's ``j1.q`` is its state: read without evaluating the outputs, and
    bitwise what the outputs say; a loop model's outputs are projected, so they are read."""
    res = compiled("robot3").simulate(1.0, dt=0.01)
    assert res.states_exact
    q = res["j1.q"]
    assert res._y is None  # no output evaluated
    np.testing.assert_array_equal(q, res.y[:, res.output_names.index("j1.q")])
    loop = compiled("fourbar").simulate(0.5, dt=0.01)
    assert not loop.states_exact
    name = next(n for n in loop.state_names if n in loop.output_names)
    np.testing.assert_array_equal(loop[name], loop.y[:, loop.output_names.index(name)])


def test_reading_one_output_evaluates_its_group_only(compiled):
    """A loop-free model's outputs are three C functions (joints; motors and force elements;
    markers and energies): result['m1.torque'] evaluates the motors' group alone, and the
    whole y, read afterwards, holds the same numbers in every column."""
    sim = compiled("robot3")
    groups = sim.model.dae.output_groups
    assert [sim.model.output_names[a] for a, _ in groups] == ["j1.q", "m1.i", "tip.x"]
    res = sim.simulate(1.0, dt=0.01)
    torque = res["m1.torque"]
    assert list(res._y_blocks) == [1] and res._y is None
    np.testing.assert_array_equal(torque, res.y[:, res.output_names.index("m1.torque")])
    again = sim.simulate(1.0, dt=0.01)
    np.testing.assert_array_equal(again.y, res.y)  # all groups at once, as one read of y
    energy = again["energy.kinetic"] + again["energy.potential"] + again["energy.magnetic"]
    assert np.all(np.isfinite(energy)) and np.ptp(energy) > 0
