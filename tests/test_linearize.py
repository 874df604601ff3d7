"""Linearization (emdyn.linearize) and modes (emdyn.modes): closed forms, finite
differences of the residual-based ODE, free-joint minimal coordinates, loops, the CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import emdyn
from emdyn.analysis import equilibrium, linearize
from emdyn.analysis.modal import modes
from emdyn.analysis.point import quat_left
from emdyn.model.model import Model

from conftest import SPECS

FLOATING = """
format: emdyn/1
name: floating
gravity: [0, 0, 0]
bodies:
  hub:
    mass: 3 kg
    inertia: {xx: 0.2, yy: 0.3, zz: 0.12}
  wheel:
    mass: 1 kg
    inertia: {xx: 0.05, yy: 0.07, zz: 0.04}
joints:
  float:
    type: free
    parent: world
    child: hub
  axle:
    type: revolute
    parent: hub
    child: wheel
    axis: [0, 0, 1]
force_elements:
  torsion: {type: spring_damper, joint: axle, stiffness: 2 N*m/rad, damping: 0}
"""

#: The same two bodies with the wheel's axle off the hub's centre and tilted, so that
#: every coordinate couples (for the finite-difference check).
FLOATING_OFFSET = FLOATING.replace("    axis: [0, 0, 1]\n",
                                   "    axis: [0, 0.6, 0.8]\n    parent_frame: {position: [0.2, -0.1, 0.05]}\n"
                                   "    child_frame: {position: [0.03, 0, -0.02]}\n")


def _pars(model):
    return dict(zip(model.parameters.names, model.parameters.values))


def _xd_of(model, x, u, p, t=0.0):
    """x' solving F(t, x, x', p, u) = 0 (F is affine in x'; E non-singular here)."""
    z = np.zeros_like(x)
    F = np.array(model.residual(t, x, z, p, u)).ravel()
    E = np.array(model.newton(t, x, z, p, u, 1.0)) - np.array(model.newton(t, x, z, p, u, 0.0))
    return -np.linalg.solve(E, F)


# -- (1) motor_inertia: a linear system with hand-derived matrices --------------------
def test_motor_inertia_matrices_and_modes():
    model = emdyn.load(SPECS / "motor_inertia.yaml")
    lm = linearize(model)
    pv = _pars(model)
    g = lambda k: pv[f"motors.m1.{k}"]
    N, J_load = g("gear"), pv["bodies.flywheel.inertia.zz"]
    J = J_load + N**2 * g("rotor_inertia")
    b = g("damping")
    A = np.array([[0, 1, 0],
                  [0, -N**2 * b / J, N * g("Kb") / J],
                  [0, -g("Ka") * N / g("La"), -g("Ra") / g("La")]])
    B = np.array([[0], [0], [1 / g("La")]])
    assert lm.state_names == ("shaft.q", "shaft.qd", "m1.i") and lm.input_names == ("m1.vin",)
    np.testing.assert_allclose(lm.A, A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lm.B, B, rtol=1e-12, atol=1e-12)
    # outputs: the generated torque N Kb I, and the shaft torque = J_load w' (x' substituted)
    y = {n: k for k, n in enumerate(lm.output_names)}
    np.testing.assert_allclose(lm.C[y["m1.torque"]], [0, 0, N * g("Kb")], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lm.C[y["m1.shaft_torque"]], J_load * A[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lm.D[y["m1.v"]], [1.0], rtol=0, atol=0)
    np.testing.assert_allclose(lm.D[y["m1.shaft_torque"]], [0.0], atol=1e-12)

    # (J s + N^2 b)(La s + Ra) + N^2 Ka Kb = 0, and the free shaft angle
    roots = np.roots([J * g("La"), J * g("Ra") + N**2 * b * g("La"), N**2 * b * g("Ra") + N**2 * g("Ka") * g("Kb")])
    lam = np.sort_complex(np.linalg.eigvals(lm.A))
    expected = np.sort_complex(np.concatenate([[0.0], roots]))
    np.testing.assert_allclose(lam, expected, rtol=1e-12, atol=1e-12)

    modal = modes(lm)
    assert modal.kinds == ("rigid-body", "electromechanical")
    rigid, em = modal.modes
    assert rigid.dominant == ("shaft.q",)
    wn = abs(roots[0])
    assert em.frequency == pytest.approx(wn / (2 * np.pi), rel=1e-12)              # 42.99 Hz
    assert em.damping_ratio == pytest.approx(-roots[0].real / wn, rel=1e-12)        # 0.119
    assert 0.3 < em.electrical_share < 0.7   # kinetic <-> magnetic exchange: about half each
    assert set(em.dominant) == {"shaft.qd", "m1.i"}


# -- (2) pendulum: small oscillations about the hanging equilibrium -------------------
def test_pendulum_about_hanging_equilibrium():
    model = emdyn.load(SPECS / "pendulum.yaml")
    x_eq = equilibrium(model)            # from the spec's q0 = 10 deg, zero input
    np.testing.assert_allclose(x_eq, 0.0, atol=1e-12)
    lm = linearize(model, x_eq, [0.0])
    np.testing.assert_allclose(lm.xd_op, 0.0, atol=1e-12)
    pv = _pars(model)
    g = lambda k: pv[f"motors.m1.{k}"]
    N, m, L, grav = g("gear"), pv["bodies.rod.mass"], 0.5, 9.81
    J = m * L**2 / 3 + N**2 * g("rotor_inertia")                 # rod about its end + reflected rotor
    k = m * grav * L / 2
    # viscous damping and the slope of the smoothed Coulomb friction tanh(w / w_s) at rest
    c = N**2 * (g("damping") + g("static_friction") / g("friction_smoothing"))
    La, Ra, KK = g("La"), g("Ra"), N**2 * g("Ka") * g("Kb")
    # (J s^2 + c s + k)(La s + Ra) + N^2 Ka Kb s = 0
    cubic = np.polymul([J, c, k], [La, Ra]) + np.array([0, 0, KK, 0])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(lm.A)), np.sort_complex(np.roots(cubic)),
                               rtol=1e-10)
    modal = modes(lm)
    slow, em = modal.modes
    assert slow.kind == "mechanical" and slow.dominant == ("pivot.q",) and not slow.oscillatory
    assert em.kind == "electromechanical" and em.oscillatory
    # back-EMF damping N^2 Ka Kb / Ra dwarfs sqrt(J k): creep with time constant ~ (c + KK/Ra) / k
    assert slow.frequency * 2 * np.pi == pytest.approx(k / (c + KK / Ra), rel=0.01)

    # ideal torque with zero command: the bare rod pendulum sqrt(3 g / 2 L)
    ideal = modes(linearize(model.with_mode("ideal"), np.zeros(2), [0.0]))
    assert len(ideal.modes) == 1
    assert ideal.modes[0].frequency == pytest.approx(np.sqrt(3 * grav / (2 * L)) / (2 * np.pi), rel=1e-12)
    assert ideal.modes[0].damping_ratio == pytest.approx(0.0, abs=1e-12)


# -- (3) a free-floating pair: minimal coordinates for the quaternion -----------------
def _exp_quat(r):
    th = np.linalg.norm(r)
    if th == 0:
        return np.array([1.0, 0, 0, 0])
    return np.concatenate([[np.cos(th / 2)], np.sin(th / 2) * r / th])


def _right_jacobian(r):
    """J_r of SO(3): body angular velocity = J_r(r) r' for R = R0 Exp(r) (stable forms)."""
    th = np.linalg.norm(r)
    K = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    a = 0.5 * (np.sinc(th / (2 * np.pi)) ** 2)                     # (1 - cos th) / th^2
    b = 1 / 6 - th**2 / 120 if th < 1e-3 else (th - np.sin(th)) / th**3
    return np.eye(3) - a * K + b * K @ K


def _minimal_rate(model, x_op, p, delta, qi):
    """d(delta)/dt of the residual's ODE in the chart x = x_op (+) delta, quaternion by the
    exponential map (independent of emdyn.linearize's Gibbs chart; they agree to 2nd order)."""
    x = x_op.copy()
    rot = delta[qi + 3:qi + 6]
    x[qi:qi + 3] = x_op[qi:qi + 3] + delta[qi:qi + 3]
    x[qi + 3:qi + 7] = quat_left(x_op[qi + 3:qi + 7]) @ _exp_quat(rot)
    x[qi + 7:] = x_op[qi + 7:] + delta[qi + 6:]
    xd = _xd_of(model, x, np.zeros(0), p)
    quat, quat_d = x[qi + 3:qi + 7], xd[qi + 3:qi + 7]
    w_body = 2 * (quat_left(quat).T @ quat_d)[1:]                  # 2 vec(quat* (x) quat')
    out = np.delete(xd, range(qi + 6, qi + 7))                      # drop one of 4 quaternion slots
    out[qi + 3:qi + 6] = np.linalg.solve(_right_jacobian(rot), w_body)
    return out


def test_free_floating_pair_modes(write_spec):
    model = emdyn.load(write_spec(FLOATING))
    lm = linearize(model)
    assert lm.state_names == ("float.px", "float.py", "float.pz", "float.rx", "float.ry", "float.rz", "axle.q",
                              "float.wx", "float.wy", "float.wz", "float.vx", "float.vy", "float.vz", "axle.qd")
    modal = modes(lm)
    # 6 rigid-body modes (each a double zero: position and momentum), no 13th zero from
    # the quaternion's norm, and the torsion mode sqrt(k (1/J_hub + 1/J_wheel))
    assert modal.n_zero_eigenvalues == 12
    assert len(modal.of_kind("rigid-body")) == 6
    assert {m.dominant for m in modal.of_kind("rigid-body")} == {(n,) for n in lm.state_names[:6]}
    (torsion,) = modal.of_kind("mechanical")
    assert torsion.frequency == pytest.approx(np.sqrt(2.0 * (1 / 0.12 + 1 / 0.04)) / (2 * np.pi), rel=1e-12)
    assert len(modal.modes) == 7


def test_free_floating_A_matches_finite_differences(write_spec):
    model = emdyn.load(write_spec(FLOATING_OFFSET))
    p = model.parameter_vector()
    # a tumbling, translating hub at a general attitude, the wheel turning
    x_op = model.default_x0()
    quat = np.array([0.8, 0.3, -0.4, 0.2])
    x_op[0:3] = [0.1, -0.2, 0.3]
    x_op[3:7] = quat / np.linalg.norm(quat)
    x_op[7] = 0.4
    x_op[8:14] = [0.3, -0.2, 0.5, 0.1, 0.0, 0.2]
    x_op[14] = 1.0
    lm = linearize(model, x_op)
    assert not np.allclose(lm.xd_op, 0)                            # not an equilibrium
    n, h = lm.n_states, 1e-6
    A_fd = np.zeros((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        A_fd[:, k] = (_minimal_rate(model, x_op, p, e, 0) - _minimal_rate(model, x_op, p, -e, 0)) / (2 * h)
    scale = np.maximum(1.0, np.abs(A_fd))
    assert np.max(np.abs(lm.A - A_fd) / scale) < 1e-6
    # the kinematic block of a spinning body: r' = w + r x w / 2 -> dr'/dr = -[w]x / 2
    w = x_op[8:11]
    np.testing.assert_allclose(lm.A[3:6, 3:6], -0.5 * np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]],
                                                                 [-w[1], w[0], 0]]), atol=1e-12)
    # the map x = x_op (+) dz keeps a unit quaternion and agrees with the tangent T
    dz = 1e-4 * np.arange(1, n + 1)
    x1 = lm.retract(dz)
    assert np.linalg.norm(x1[3:7]) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(x1 - x_op, lm.tangent @ dz, atol=1e-7)


# -- (4) robot3 at a general pose: against finite differences of x'(x, u) and y -------
def test_robot3_against_finite_differences():
    model = emdyn.load(SPECS / "robot3.yaml")
    p = model.parameter_vector()
    x_op = model.default_x0()
    x_op[:3] = [0.4, 0.7, -1.1]
    x_op[3:6] = [0.2, -0.3, 0.5]
    x_op[6:9] = [0.5, -1.0, 0.3]
    u_op = np.array([0.02, -0.05, 0.01])
    lm = linearize(model, x_op, u_op)
    assert lm.state_names == model.state_names                    # nothing to reduce
    n, m, h = len(x_op), len(u_op), 1e-6
    f = lambda x, u: _xd_of(model, x, u, p)
    y = lambda x, u: np.array(model.outputs(0.0, x, f(x, u), p, u)).ravel()
    A_fd, C_fd = np.zeros((n, n)), np.zeros((len(model.output_names), n))
    B_fd, D_fd = np.zeros((n, m)), np.zeros((len(model.output_names), m))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        A_fd[:, k] = (f(x_op + e, u_op) - f(x_op - e, u_op)) / (2 * h)
        C_fd[:, k] = (y(x_op + e, u_op) - y(x_op - e, u_op)) / (2 * h)
    for k in range(m):
        e = np.zeros(m)
        e[k] = h
        B_fd[:, k] = (f(x_op, u_op + e) - f(x_op, u_op - e)) / (2 * h)
        D_fd[:, k] = (y(x_op, u_op + e) - y(x_op, u_op - e)) / (2 * h)
    for exact, fd in ((lm.A, A_fd), (lm.B, B_fd), (lm.C, C_fd), (lm.D, D_fd)):
        assert np.max(np.abs(exact - fd) / np.maximum(1.0, np.abs(fd))) < 1e-6
    np.testing.assert_allclose(lm.xd_op, f(x_op, u_op), rtol=1e-12, atol=1e-12)


# -- loops: the four-bar reduced to its crank ----------------------------------------
def test_fourbar_reduced_against_energy_closed_form():
    model = emdyn.load(SPECS / "fourbar.yaml")
    x_eq = equilibrium(model)
    nq = model.tree.nq
    lm = linearize(model, x_eq, [0.0])
    assert lm.state_names == ("j1.q", "j1.qd", "m1.i")             # dependent j2, j3 and lambda, mu gone
    # the crank's reduced inertia s^T M s and the potential's curvature along the loop
    theta0, h = x_eq[0], 1e-3

    def q_of(theta):
        q = x_eq[:nq].copy()
        q[0] = theta
        return model.assemble(q, np.zeros(model.tree.nv))[0]

    s = (q_of(theta0 + h) - q_of(theta0 - h)) / (2 * h)
    pot = model.output_names.index("energy.potential")

    def V(theta):
        x = np.concatenate([q_of(theta), np.zeros(len(x_eq) - nq)])
        y = np.array(model.outputs(0.0, x, np.zeros_like(x), model.parameter_vector(), [0.0])).ravel()
        return y[pot]

    k = (V(theta0 + h) - 2 * V(theta0) + V(theta0 - h)) / h**2
    pv = _pars(model)
    g = lambda name: pv[f"motors.m1.{name}"]
    N = g("gear")
    J = s @ model.mass_matrix(x_eq[:nq]) @ s + N**2 * g("rotor_inertia")
    c = N**2 * (g("damping") + g("static_friction") / g("friction_smoothing"))
    cubic = np.polymul([J, c, k], [g("La"), g("Ra")]) + np.array([0, 0, N**2 * g("Ka") * g("Kb"), 0])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(lm.A)), np.sort_complex(np.roots(cubic)),
                               rtol=1e-5)
    # the tangent-space formulation (other multipliers, accelerations as states): same A
    ts = Model(dataclasses.replace(model.spec, index_reduction="tangent_space"))
    x_ts = np.zeros(len(ts.states))
    x_ts[:len(x_eq) - 2 * len(model.loops.rows)] = x_eq[:len(x_eq) - 2 * len(model.loops.rows)]
    lm_ts = linearize(ts, x_ts, [0.0])
    np.testing.assert_allclose(lm_ts.A, lm.A, rtol=1e-9, atol=1e-9)


def test_off_constraint_point_is_refused():
    model = emdyn.load(SPECS / "fourbar.yaml")
    x = model.default_x0()
    x[1] += 0.1
    with pytest.raises(emdyn.EmdynError, match="loop constraints"):
        linearize(model, x)


# -- (5) the CLI ------------------------------------------------------------------------
def test_cli_modes_prints_and_plots(tmp_path, capsys):
    from emdyn.cli.main import main

    png = tmp_path / "modes.png"
    assert main(["modes", str(SPECS / "motor_inertia.yaml"), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    f = modes(linearize(emdyn.load(SPECS / "motor_inertia.yaml"))).modes[1].frequency
    assert f"{f:.5g}" in out and "42.987" in out and "electromechanical" in out and "rigid-body" in out
    assert png.stat().st_size > 10_000
    assert main(["modes", str(SPECS / "pendulum.yaml"), "--at", "equilibrium", "--mode", "ideal"]) == 0
    assert f"{np.sqrt(3 * 9.81 / 1.0) / (2 * np.pi):.5g}" in capsys.readouterr().out


def test_emdyn_linearize_stays_callable_after_its_module_is_imported():
    """Importing the module emdyn.analysis.linear (as `emdyn modes` does) leaves
    emdyn.linearize the function: the module has another name."""
    import emdyn.analysis.linear  # noqa: F401

    model = emdyn.load(SPECS / "pendulum.yaml")
    assert emdyn.linearize(model).A.shape == linearize(model).A.shape


@pytest.mark.parametrize("spec", ["fourbar", "slider_crank", "robot3_parallelogram"])
def test_loop_outputs_have_finite_rows_at_rest(spec):
    """The constraint-violation outputs were norm_2, whose derivative at exactly 0 is 0/0:
    a NaN row in C for every loop model linearized at rest."""
    lm = emdyn.linearize(emdyn.load(SPECS / f"{spec}.yaml"))
    assert np.all(np.isfinite(lm.C)) and np.all(np.isfinite(lm.D))


def test_a_bent_flexible_panel_linearizes():
    """The antenna with N(0, 0.01 rad) on every panel hinge: the residual's terms are
    ~1e5 N m and Newton stalls at ~1e-8 in round-off, which an absolute 1e-10 refused;
    A still matches central differences of the residual."""
    model = emdyn.load(SPECS / "antenna.yaml")
    x = model.default_x0()
    rng = np.random.default_rng(0)
    bent = [i for i, s in enumerate(model.states) if s.kind == "q" and "_e" in s.name]
    assert len(bent) > 10
    x[bent] = rng.normal(0.0, 0.01, size=len(bent))
    lm = emdyn.linearize(model, x, [0.0, 0.0])
    assert np.all(np.isfinite(lm.A)) and lm.A.shape[0] == lm.A.shape[1]


def test_modes_says_when_the_equilibrium_is_unstable(capsys):
    from emdyn.cli import main as cli

    assert cli.main(["modes", str(SPECS / "fourbar.yaml"), "--at", "equilibrium"]) == 0
    out = capsys.readouterr().out
    assert "a static equilibrium with zero inputs (Newton from the spec's start)" in out
    assert "note: this equilibrium is unstable: 1 mode(s) grow, the fastest at Re(lambda) = 0.003694 1/s" in out
    assert cli.main(["modes", str(SPECS / "pendulum.yaml"), "--at", "equilibrium"]) == 0
    assert "unstable" not in capsys.readouterr().out
    # robot3 without motors or friction, hanging: undamped modes whose computed eigenvalues
    # have Re = 1.8e-25 1/s were called growing (from the review)
    assert cli.main(["modes", str(SPECS / "robot3.yaml"), "--at", "equilibrium", "--mode", "ideal",
                     "--set", "gravity.x=0.5"]) == 0
    out = capsys.readouterr().out
    assert "unstable" not in out and " 0.0000 " in out  # (undamped: zeta prints 0)


def test_linearize_with_loop_parameters_assembles_the_start_again():
    """A moved cut joint with the default x_op: 'x_op violates the loop constraints by 0.02'."""
    model = emdyn.load(SPECS / "fourbar.yaml")
    lm = emdyn.linearize(model, params={"joints.j4.parent_frame.position.x": 0.42})
    assert np.all(np.isfinite(lm.A))


def test_mode_plot_titles(tmp_path):
    """'zeta -0' in a title (the table printed 0), no 'r' for a real mode's corner
    frequency, and a one-column suptitle cut off at 3.6 in."""
    import matplotlib

    matplotlib.use("Agg")
    from emdyn.viz.modes import plot_mode_shapes

    model = emdyn.load(SPECS / "pendulum.yaml", mode="ideal")
    fig = plot_mode_shapes(modes(emdyn.linearize(model)), model, None, n=1)
    titles = [ax.get_title() for ax in fig.axes]
    assert any(t.startswith("mode 1: 0.8568 Hz, zeta 0.0000\n") for t in titles), titles  # as the table
    assert "\n(markers drawn" in fig._suptitle.get_text()
    model = emdyn.load(SPECS / "pendulum.yaml")
    fig = plot_mode_shapes(modes(emdyn.linearize(model)), model, None, n=1)
    assert any("Hzr, zeta 1.0000" in ax.get_title() for ax in fig.axes), [ax.get_title() for ax in fig.axes]


def test_a_current_loop_mode_is_electrical():
    """robot3's current-feedback loops (~10.7 kHz, the driver's 15 us) are currents alone:
    they were labelled electromechanical."""
    modal = modes(emdyn.linearize(emdyn.load(SPECS / "robot3.yaml")))
    fast = [m for m in modal.modes if m.frequency > 5e3]
    assert len(fast) == 3 and all(m.kind == "electrical" and m.electrical_share > 0.99 for m in fast), \
        [(m.frequency, m.kind, m.electrical_share) for m in fast]
    assert any(m.kind in ("mechanical", "electromechanical") for m in modal.modes)


def _static_residual(model, x):
    return np.linalg.norm(np.array(model.residual(0.0, x, np.zeros_like(x), model.parameter_vector(),
                                                  np.zeros(len(model.inputs)))).ravel())


def test_equilibrium_angles_within_one_turn():
    """robot3 starts horizontal, where gravity's torques ~ cos q have zero slope, so Gauss-
    Newton's first step is enormous: unbounded, it wound joint 3 up by 5087 turns (31963
    rad) and only the wrap at the end hid it. Steps now turn a joint by at most
    EQUILIBRIUM_MAX_TURN, the first along the fall of the potential: both links hang down
    (a bounded step along Gauss-Newton's direction alone turned link 3 upright)."""
    model = emdyn.load(SPECS / "robot3.yaml")
    x = equilibrium(model)
    q = x[[model.state_names.index(f"j{k}.q") for k in (1, 2, 3)]]
    np.testing.assert_allclose(q, [0.0, -np.pi / 2, 0.0], atol=1e-9)
    assert _static_residual(model, x) < 1e-8


def test_equilibrium_from_a_point_where_newton_stalls():
    """robot3 in ideal mode starts horizontal, where gravity's torques ~ cos q have zero
    slope and the motors are gone: the Gauss-Newton step is exactly zero there (it used to
    end in "no static equilibrium found", then in link 2 up with link 3 upright on it from
    a kick). Along the fall of the potential both links hang; joint 1, about the
    vertical, which gravity does not see, keeps its start value."""
    model = emdyn.load(SPECS / "robot3.yaml", mode="ideal")
    x = equilibrium(model)
    assert _static_residual(model, x) < 1e-8
    q = x[[model.state_names.index(f"j{k}.q") for k in (1, 2, 3)]]
    assert q[0] == 0.0
    np.testing.assert_allclose(q[1:], [-np.pi / 2, 0.0], atol=1e-9)


@pytest.mark.parametrize("name", ["fourbar", "slider_crank", "robot3_parallelogram"])
@pytest.mark.parametrize("mode", ["motor", "ideal"])
def test_equilibrium_from_a_far_guess_takes_bounded_steps(name, mode):
    """From q = 0 (the loops open; the slider-crank at its dead point): unbounded Gauss-
    Newton jumped fourbar's rocker to 5.2e5 rad and the slider-crank's rod to 2.9e6 rad,
    where whole turns no longer come off exactly. Bounded steps end within a turn."""
    model = emdyn.load(SPECS / f"{name}.yaml", mode=mode)
    x = equilibrium(model, np.zeros(len(model.states)))
    assert _static_residual(model, x) < 1e-8
    angles = [i for i, s in enumerate(model.states) if s.kind == "q" and s.unit == "rad"]
    assert np.all(np.abs(x[angles]) <= np.pi)


@pytest.mark.parametrize("mass, length", [(1.0, 0.5), (0.001, 0.01)])
def test_equilibrium_from_horizontal_whatever_the_size_of_the_forces(write_spec, mass, length):
    """A rod pendulum released horizontal, a flat start: the step along gravity's fall is
    a turn, not the force itself (a 1 g, 1 cm rod's 5e-5 N m force taken as a step in rad
    crawled for all 50 iterations, from the review); it hangs straight down either way."""
    model = emdyn.load(write_spec(f"""
        format: emdyn/1
        gravity: [0, -9.81, 0]
        bodies:
          rod: {{mass: {mass}, shape: {{type: rod, length: {length} m, axis: y, center: [0, {-length / 2}, 0]}}}}
        joints:
          pivot: {{type: revolute, parent: world, child: rod, axis: [0, 0, 1], q0: 90 deg}}
        """))
    x = equilibrium(model)
    assert abs(x[model.state_names.index("pivot.q")]) < 1e-9
    assert _static_residual(model, x) < 1e-8 * mass * length

def test_equilibrium_of_a_heavy_arm_is_judged_relative_to_its_loads(write_spec):
    """A two-link arm of 34.3 t, 19.1 m links on springs: its 1.3e7 N m of gravity torque
    settle at a rounding floor of ~2e-9 N m, which the absolute bound 1e-10 (1 + |x|)
    never admitted, and Newton idled for 45 iterations (from a review). Judged row by
    row against the loads, it returns; the springs' torques then balance gravity's."""
    mass, length = 34300.0, 19.1
    k = 2 * mass * 9.81 * length
    rod = f"{{mass: {mass} kg, shape: {{type: rod, length: {length} m, axis: x, center: [{length / 2}, 0, 0]}}}}"
    model = emdyn.load(write_spec(f"""
        format: emdyn/1
        gravity: [0, -9.81, 0]
        bodies: {{rod: {rod}, rod2: {rod}}}
        joints:
          pivot: {{type: revolute, parent: world, child: rod, axis: [0, 0, 1]}}
          elbow: {{type: revolute, parent: rod, child: rod2, axis: [0, 0, 1], parent_frame: {{position: [{length}, 0,
                                                                                                         0]}}}}
        force_elements:
          s1: {{type: spring_damper, joint: pivot, stiffness: {k} N*m/rad, damping: 0}}
          s2: {{type: spring_damper, joint: elbow, stiffness: {k} N*m/rad, damping: 0}}
        """))
    x = equilibrium(model)
    q = x[:2]
    gravity = -model.inverse_dynamics(q, np.zeros(2), np.zeros(2))  # gravity's joint torques at q
    np.testing.assert_allclose(k * q, gravity, rtol=1e-9)  # the springs hold it there
    assert abs(q[0]) > 0.5  # it sagged (measured q = -0.722, -0.159 rad)

def test_equilibrium_refuses_a_guess_or_input_of_the_wrong_size_or_not_finite():
    model = emdyn.load(SPECS / "robot3.yaml")
    with pytest.raises(ValueError, match=r"x_guess has 3 entries; 'robot3' has 9 states \(j1.q, j2.q"):
        equilibrium(model, np.zeros(3))
    bad = model.default_x0()
    bad[model.state_names.index("m2.i")] = np.nan
    with pytest.raises(ValueError, match="x_guess is not finite at m2.i$"):
        equilibrium(model, bad)
    with pytest.raises(ValueError, match=r"u has 2 entries; 'robot3' has 3 inputs \(m1.vin, m2.vin, m3.vin\)"):
        equilibrium(model, u=[1.0, 2.0])
    with pytest.raises(ValueError, match="u must be a vector of 3 numbers"):
        equilibrium(model, u="12 V")


def test_a_slow_mode_of_a_stiff_model_is_not_taken_for_a_zero_eigenvalue():
    """The antenna at rest (as `emdyn modes --at equilibrium` finds it): ||A|| is 6.7e7 1/s
    from the current loops, and the null-space tolerance scaled with it took in the 7 s
    hinge drive mode (lambda = -0.14 1/s): 14 zero eigenvalues, that mode missing from the
    table (from the review). 13 zeros: the free base's 6 double ones and hinge2's."""
    model = emdyn.load(SPECS / "antenna.yaml")
    u = np.zeros(len(model.inputs))
    modal = modes(linearize(model, equilibrium(model, model.initial_state()[0], u), u))
    assert modal.n_zero_eigenvalues == 13
    slow = [m for m in modal.modes if m.kind != "rigid-body" and abs(m.eigenvalue) < 1.0]
    assert len(slow) == 1 and slow[0].eigenvalue == pytest.approx(-0.1398, rel=1e-3)
    assert "hinge2.qd" in slow[0].dominant


def test_mode_plot_takes_identical_modes_and_still_markers(tmp_path, write_spec):
    """Two identical modes (twin drives) crashed the plot: Mode's == compares arrays. A
    marker the mode cannot move (the four-bar's tip, then on its closure) was drawn at a
    scale of 1.3e6 rad, off the mechanism (both from the review): here a marker on the
    crank's ground pivot."""
    import matplotlib

    matplotlib.use("Agg")
    from emdyn.viz.modes import plot_mode_shapes

    model = emdyn.load(SPECS / "pendulum.yaml")
    modal = modes(emdyn.linearize(model))
    twin = dataclasses.replace(modal, modes=(modal.modes[0], modal.modes[0]))
    fig = plot_mode_shapes(twin, model, None, n=2)
    assert [ax.get_title().split(":")[0] for ax in fig.axes[:2]] == ["mode 1", "mode 2"]
    text = (SPECS / "fourbar.yaml").read_text()
    coupler_point = "      tip: [0.175, 0.1, 0]\n"
    crank = "    shape: {type: rod, length: 0.1 m, axis: x, center: [0.05, 0, 0]}\n"
    assert coupler_point in text and text.count(crank) == 1
    text = text.replace(coupler_point, "      {}\n").replace(crank, crank + "    markers: {pivot: [0, 0, 0]}\n")
    model = emdyn.load(write_spec(text))
    u = np.zeros(len(model.inputs))
    lm = emdyn.linearize(model, equilibrium(model, model.initial_state()[0], u), u)
    fig = plot_mode_shapes(modes(lm), model, None, n=1)
    shape_axes = [ax for ax in fig.axes if ax.get_xlabel().endswith("[m]")]
    (drawn,) = shape_axes
    points = np.vstack([np.column_stack(line.get_data()) for line in drawn.get_lines()])
    assert np.ptp(points, axis=0).max() < 1e-9  # every drawn pose is the operating point
    assert "no marker moves in this mode" in [t.get_text() for t in drawn.texts]


@pytest.mark.parametrize("name", ["antenna", "antenna_slew"])
def test_a_stiff_model_in_ideal_mode_has_a_consistent_start(name):
    """`emdyn modes --mode ideal` failed on both antennas: the start's Newton stopped at the
    rounding floor of the beams' stiff terms (5e-10) against a bound scaled by the static
    residual alone (from the review); linearize's own consistent point already scaled so."""
    model = emdyn.load(SPECS / f"{name}.yaml", mode="ideal")
    x, xd = model.initial_state()
    F = np.array(model.init_residual(0.0, x, xd, model.parameter_vector(None), model.input_values(0.0))).ravel()
    assert np.linalg.norm(F) < 1e-8
    assert modes(emdyn.linearize(model, x)).modes
