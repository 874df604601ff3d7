"""Physics of the symbolic model: closed-form solutions and the power balance."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

import emdyn

from conftest import SPECS


def motor_inertia_closed_form(model, t):
    """x(t), x'(t) of the linear motor_inertia system from the matrix exponential.

    J w' = N Kb I - N^2 b w ;  La I' = V - Ra I - Ka N w ;  q' = w, with
    J = J_load + N^2 J_rotor, all from the model's own parameter table.
    """
    p = dict(zip(model.parameters.names, model.parameters.values))
    g = lambda k: p[f"motors.m1.{k}"]
    N = g("gear")
    J = p["bodies.flywheel.inertia.zz"] + N**2 * g("rotor_inertia")
    V = 24.0
    A = np.array([[0, 1, 0],
                  [0, -N**2 * g("damping") / J, N * g("Kb") / J],
                  [0, -g("Ka") * N / g("La"), -g("Ra") / g("La")]])
    b = np.array([0, 0, V / g("La")])
    # augmented exponential: d/dt [x; 1] = [[A, b], [0, 0]] [x; 1]
    Aug = np.zeros((4, 4))
    Aug[:3, :3], Aug[:3, 3] = A, b
    x = expm(Aug * t)[:3, 3]
    return x, A @ x + b


def test_motor_inertia_residual_vanishes_on_closed_form():
    model = emdyn.load(SPECS / "motor_inertia.yaml")
    assert model.state_names == ("shaft.q", "shaft.qd", "m1.i")
    p = model.parameter_vector()
    worst = 0.0
    for t in np.linspace(0.0, 0.5, 26):
        x, xd = motor_inertia_closed_form(model, t)
        F = np.array(model.residual(t, x, xd, p, model.input_values(t))).ravel()
        # scale of each row: its largest term
        scale = np.array([1.0 + abs(xd[0]) + abs(x[1]), 1.0 + abs(xd[1]), 24.0])
        worst = max(worst, np.max(np.abs(F) / scale))
    assert worst < 1e-12, worst
    # and it is not trivially satisfied: a 1 % wrong current breaks it
    x, xd = motor_inertia_closed_form(model, 0.1)
    x[2] *= 1.01
    F = np.array(model.residual(0.1, x, xd, p, model.input_values(0.1))).ravel()
    assert np.abs(F).max() > 1e-3


def _power_balance_terms(model):
    """Symbolic dE/dt and the power sources/sinks of the model's outputs."""
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", len(model.states))
    xd = ca.SX.sym("xd", len(model.states))
    p = ca.SX.sym("p", len(model.parameters))
    u = ca.SX.sym("u", len(model.inputs))
    y = model.outputs(t, x, xd, p, u)
    idx = {n: i for i, n in enumerate(model.output_names)}
    energy = sum(y[idx[f"energy.{k}"]] for k in ("kinetic", "potential", "magnetic"))
    dE = ca.jtimes(energy, x, xd)
    sources = 0
    for m in model.spec.motors:
        sources += y[idx[f"{m.name}.power"]] - y[idx[f"{m.name}.loss_resistive"]] \
            - y[idx[f"{m.name}.loss_mechanical"]] - y[idx[f"{m.name}.emf_mismatch"]]
    for f in model.spec.force_elements:
        sources -= y[idx[f"{f.name}.loss"]]
    return ca.Function("balance", [t, x, xd, p, u], [dE, sources])


@pytest.mark.parametrize("spec", ["robot3.yaml", "pendulum.yaml", "motor_inertia.yaml"])
def test_power_balance_at_random_states(spec):
    """d/dt(kinetic + potential + La I^2/2) = V_t I - Ra I^2 - damping/friction - (Ka - Kb) w I.

    At random states x with x' solved from F = 0 (so the equations of motion hold)."""
    model = emdyn.load(SPECS / spec)
    balance = _power_balance_terms(model)
    rng = np.random.default_rng(7)
    p = model.parameter_vector()
    worst = 0.0
    for _ in range(30):
        x = rng.normal(size=len(model.states)) * np.array([2.0 if s.kind == "q" else 1.0 for s in model.states])
        t = rng.uniform(0, 3)
        _, xd = model.initial_state(x0=x)  # solves F(t=0...) - inputs at t = 0
        u = model.input_values(0.0)
        F = np.array(model.residual(0.0, x, xd, p, u)).ravel()
        assert np.abs(F).max() < 1e-9 * (1 + np.abs(xd).max())
        dE, sources = (float(v) for v in balance(t, x, xd, p, u))
        worst = max(worst, abs(dE - sources) / max(1.0, abs(dE), abs(sources)))
    assert worst < 1e-10, worst


def test_ideal_mode_applies_the_commanded_torque():
    motor = emdyn.load(SPECS / "robot3.yaml")
    ideal = motor.with_mode("ideal")
    assert ideal.state_names == ("j1.q", "j2.q", "j3.q", "j1.qd", "j2.qd", "j3.qd")
    x = np.zeros(6)
    y = np.array(ideal.outputs(0.5, x, np.zeros(6), ideal.parameter_vector(), ideal.input_values(0.5))).ravel()
    out = dict(zip(ideal.output_names, y))
    # 500, 500, 100 N*mm asked for on 0-1 s (seed §5), delivered exactly in ideal mode
    np.testing.assert_allclose([out["m1.torque"], out["m2.torque"], out["m3.torque"]], [0.5, 0.5, 0.1], rtol=1e-12)


def test_current_feedback_static_gain_is_seed_eq23():
    """At stall (w = 0), steady state: I = A Vin / (Ra + (1 + A) R1) (Eq. 23 with R_m = Ra)."""
    model = emdyn.load(SPECS / "robot3.yaml")
    p = model.parameter_vector()
    u = model.input_values(0.5)
    # solve the circuit row for I with xd = 0, w = 0: F_circuit(I) = 0
    x = np.zeros(9)
    for _ in range(20):
        F = np.array(model.residual(0.5, x, np.zeros(9), p, u)).ravel()
        J = np.array(model.newton(0.5, x, np.zeros(9), p, u, 0.0))
        dx = np.zeros(9)
        dx[6:] = np.linalg.solve(J[6:, 6:], F[6:])
        x -= dx
    A, R1, Ra = 100.0, 10.0, 0.96
    np.testing.assert_allclose(x[6:], A * u / (Ra + (1 + A) * R1), rtol=1e-12)


def test_idas_integration_matches_closed_form():
    """Until the C integrator: CasADi's IDAS on the model's own residual (semi-explicit:
    x' = z, 0 = F(t, x, z)) against the closed form."""
    model = emdyn.load(SPECS / "motor_inertia.yaml")
    n = len(model.states)
    t, x, z = ca.SX.sym("t"), ca.SX.sym("x", n), ca.SX.sym("z", n)
    p = model.parameter_vector()
    F = model.residual(t, x, z, p, 24.0)
    x0, xd0 = model.initial_state()
    grid = np.linspace(0, 0.3, 7)
    integ = ca.integrator("idas", "idas", {"t": t, "x": x, "z": z, "ode": z, "alg": F}, 0.0, grid,
                          {"abstol": 1e-12, "reltol": 1e-12})
    sol = integ(x0=x0, z0=xd0)
    xs = np.array(sol["xf"])
    for k, tk in enumerate(grid):
        ref, _ = motor_inertia_closed_form(model, tk)
        np.testing.assert_allclose(xs[:, k], ref, rtol=1e-8, atol=1e-9)


def test_initial_state_solves_an_algebraic_current_behind_a_saturating_driver(write_spec):
    """La = 0 makes the current algebraic; with a current-feedback driver near its bus
    voltage the circuit row is nonlinear in it (the smooth saturation), and two fixed
    Newton steps left 0.0755 V on the row, 11 mA off. The root by bisection, and the C
    runtime's own initialisation, against initial_state()."""
    from scipy.optimize import brentq

    from emdyn.electrical.motor import smooth_saturation

    model = emdyn.load(write_spec("""
        format: emdyn/1
        name: la0cf
        bodies:
          flywheel: {mass: 1 kg, inertia: {xx: 0.01, yy: 0.01, zz: 0.01}}
        joints:
          shaft: {type: revolute, parent: world, child: flywheel, axis: [0, 0, 1]}
        motors:
          m1:
            catalog: be343j
            joint: shaft
            gear: 10
            static_friction: 0
            La: 0 H
            bus_voltage: 48 V
            driver: {type: current_feedback, gain: 100, sense_resistance: 0.5 ohm}
            input: 16.92 V
        """))
    x0, xd0 = model.initial_state()
    F = np.array(model.residual(0.0, x0, xd0, model.parameter_vector(), model.input_values(0.0))).ravel()
    assert np.max(np.abs(F)) < 1e-10
    m = model.spec.motors[0]
    r1, width = m.driver.sense_resistance, m.driver.saturation_width

    def circuit(i):  # (Ra + R1) I = u(V_in - R1 I) at rest (w = 0)
        return (m.Ra + r1) * i - float(smooth_saturation(ca.DM(m.driver.gain * (16.92 - r1 * i)), 48.0, width))

    exact = brentq(circuit, 0.0, 40.0, xtol=1e-14)
    assert x0[model.state_names.index("m1.i")] == pytest.approx(exact, rel=1e-12)  # measured 32.854470 A
