"""Closed kinematic loops: assembly, drift, the two formulations, an independent
minimal-coordinate solution, energy, singular configurations and loop errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import emdyn
from emdyn.errors import AssemblyError

from conftest import SPECS
from fourbar_reference import fourbar_solution

LOOP_SPECS = ("fourbar", "slider_crank", "robot3_parallelogram")
RTOL = 1e-8


@pytest.fixture(scope="session")
def loop_runs():
    """Each loop spec simulated 2 s in both formulations (compiled once per session)."""
    runs = {}
    for name in LOOP_SPECS:
        base = emdyn.load(SPECS / f"{name}.yaml")
        for method in ("stabilized", "tangent_space"):
            model = emdyn.Model(base.spec.with_index_reduction(method))
            runs[name, method] = emdyn.compile(model).simulate(2.0, dt=0.005, rtol=RTOL, atol=1e-10)
    return runs


def test_fourbar_assembly_matches_closed_form():
    model = emdyn.load(SPECS / "fourbar.yaml")
    assert model.loops.rows == (("j4", "x"), ("j4", "y"))          # planar: 2 of 5 rows
    assert {r for _, r in model.loops.dropped} == {"z", "tilt1", "tilt2"}
    A = np.array([0.0, 0.1])
    O4 = np.array([0.4, 0.0])
    d = np.linalg.norm(O4 - A)
    a = (0.35**2 - 0.3**2 + d**2) / (2 * d)
    h = np.sqrt(0.35**2 - a**2)
    B = A + a * (O4 - A) / d + h * np.array([-(O4 - A)[1], (O4 - A)[0]]) / d
    phi2 = np.arctan2(*(B - A)[::-1])
    phi3 = np.arctan2(*(O4 - B)[::-1])
    q = model.loops.q0
    np.testing.assert_allclose(q, [np.pi / 2, phi2 - np.pi / 2, phi3 - phi2], atol=1e-12)
    # a perturbed start assembles onto the same configuration (same branch)
    q2, v2 = model.assemble(q=[np.pi / 2, np.radians(-40), np.radians(-120)], v=[0.5, 0.0, 0.0])
    np.testing.assert_allclose(q2, q, atol=1e-12)
    jc = np.array(model.loops.functions["jc"](q2, model.parameter_vector()))
    assert np.abs(jc @ v2).max() < 1e-14 and v2[0] == 0.5  # the motor joint's rate is kept


def _fourbar_without_motors(write_spec, j1_start: str, extra: str = "") -> emdyn.Model:
    text = (SPECS / "fourbar.yaml").read_text()
    text = text[:text.index("motors:")].replace("    q0: 90 deg\n", j1_start, 1)
    return emdyn.load(write_spec(text + extra))


def test_a_loop_without_motors_holds_the_joint_given_a_velocity(write_spec):
    """No motor to prefer: the crank, given q0 60 deg and qd0 12 rad/s, stays independent
    (the pivoting at the guess held j2 at its -60 deg guess and moved the crank to 91.3 deg
    at rest); the other joints' q0 are the assembly's guesses."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the crank is held: nothing moved to warn about
        model = _fourbar_without_motors(write_spec, "    q0: 60 deg\n    qd0: 12\n")
    x0, names = model.default_x0(), model.state_names
    assert np.degrees(x0[names.index("j1.q")]) == pytest.approx(60.0, abs=1e-9)
    assert x0[names.index("j1.qd")] == pytest.approx(12.0, abs=1e-12)
    assert [names[i] for i in model.loops.dependent_q] == ["j2.q", "j3.q"]


def test_a_given_start_the_loop_cannot_keep_warns(write_spec):
    """The motor's crank is held at rest; a velocity also given to the coupler cannot be
    kept in a one-DOF loop: warned, naming the joint and both values."""
    text = (SPECS / "fourbar.yaml").read_text().replace("    q0: -60 deg\n", "    q0: -60 deg\n    qd0: 5\n", 1)
    with pytest.warns(UserWarning, match=r"closing the loop\(s\) \['j4'\] moved the spec's start: joint 'j2' "
                                         r"q0 -60 deg -> -58.5934 deg; joint 'j2' qd0 5 -> 0 \(") as caught:
        model = emdyn.load(write_spec(text))
    assert caught[0].filename == __file__  # the user's line, not emdyn's
    assert model.default_x0()[model.state_names.index("j1.qd")] == 0.0


def test_impossible_loop_reports_the_loop_and_residual(write_spec):
    text = (SPECS / "fourbar.yaml").read_text().replace("position: [0.4, 0, 0]", "position: [0.9, 0, 0]")
    with pytest.raises(AssemblyError) as info:
        emdyn.load(write_spec(text))
    assert info.value.loops == ("j4",) and info.value.residual > 1e-3
    assert "j4" in str(info.value) and "closure residual" in str(info.value)


def test_redundant_loop_is_reported(write_spec):
    text = (SPECS / "fourbar.yaml").read_text() + """
  j5:
    type: revolute
    cut: true
    parent: world
    child: rocker
    axis: [0, 0, 1]
    parent_frame: {position: [0.4, 0, 0]}
    child_frame: {position: [0.3, 0, 0]}
""".replace("\n  j5", "\n  j5", 1)
    text = text.replace("\nmotors:", "\n__MOTORS__:").replace("\n  j5:", "\n  j5:", 1)
    # put j5 among the joints
    head, tail = text.split("\n__MOTORS__:")
    motors, j5 = tail.split("\n  j5:")
    text = head + "\n  j5:" + j5 + "\nmotors:" + motors
    with pytest.raises(AssemblyError, match="redundant loop") as info:
        emdyn.load(write_spec(text))
    assert info.value.loops == ("j5",)


@pytest.mark.parametrize("name", LOOP_SPECS)
@pytest.mark.parametrize("method", ["stabilized", "tangent_space"])
def test_constraint_violation_stays_below_1e10(loop_runs, name, method):
    res = loop_runs[name, method]
    cut = [n for n in res.output_names if n.endswith(".violation.position")][0].split(".")[0]
    assert np.max(res[f"{cut}.violation.position"]) < 1e-10
    assert np.max(res[f"{cut}.violation.velocity"]) < 1e-10
    assert res.t[-1] == pytest.approx(2.0)


@pytest.mark.parametrize("name", LOOP_SPECS)
def test_formulations_agree(loop_runs, name):
    a, b = loop_runs[name, "stabilized"], loop_runs[name, "tangent_space"]
    q_names = [n for n in a.state_names if n.endswith(".q")]
    diff = max(np.max(np.abs(a[n] - b[n])) for n in q_names)
    assert diff < 1e-6, diff
    # The multipliers are algebraic: like IDA, the integrator keeps them out of the local
    # error test, and BDF's index-2 values carry O(1) errors for some steps after a
    # step-size change (the stabilized form, up to 1 % right after the restart at 1 s).
    # The outputs re-solve them from q, v (simulate.c, outputs_pass), so both forms give
    # the multipliers of the same state: measured 1.2e-7, 1.3e-7, 2.8e-8 relative.
    lam = [n for n in a.output_names if ".lambda." in n]
    scale = max(np.max(np.abs(a[n])) for n in lam)
    assert max(np.max(np.abs(a[n] - b[n])) for n in lam) < 1e-6 * scale


def test_fourbar_against_minimal_coordinate_solution(loop_runs):
    res = loop_runs["fourbar", "stabilized"]
    theta, omega = fourbar_solution(emdyn.load(SPECS / "fourbar.yaml").spec, res.t)
    assert np.max(np.abs(res["j1.q"] - theta)) < 1e-6
    assert np.max(np.abs(res["j1.qd"] - omega)) < 1e-5
    assert res["j1.q"][-1] - res["j1.q"][0] > 2.0  # the crank really turns


@pytest.mark.parametrize("name", LOOP_SPECS)
def test_energy_balance_multipliers_do_no_work(name):
    """Energy change = net motor power integrated over the run: the constraint forces
    J_c^T lambda do no work. Output times cluster after each input step (current
    transients) so the quadrature is far more accurate than rtol."""
    from test_simulate import _energy_residual

    sim = emdyn.compile(emdyn.load(SPECS / f"{name}.yaml"))
    t_end = 2.0
    knots = [0.0, *sim.model.breakpoints(t_end)]
    t = np.unique(np.concatenate([k + np.geomspace(1e-8, 1e-2, 400) for k in knots]
                                 + [np.linspace(0.0, t_end, 20001)]))
    res = sim.simulate(t_end, t_eval=t[t <= t_end], rtol=1e-8, atol=1e-10)
    assert _energy_residual(res, sim.model) < 100 * 1e-8


def _parallelogram_text() -> str:
    """fourbar.yaml made a parallelogram: crank = rocker = 0.1 m, coupler = ground = 0.4 m."""
    text = (SPECS / "fourbar.yaml").read_text()
    text = text.replace("length: 0.35 m, axis: x, center: [0.175, 0, 0]", "length: 0.4 m, axis: x, center: [0.2, 0, 0]")
    text = text.replace("length: 0.3 m, axis: x, center: [0.15, 0, 0]", "length: 0.1 m, axis: x, center: [0.05, 0, 0]")
    text = text.replace("position: [0.35, 0, 0]", "position: [0.4, 0, 0]")
    text = text.replace("child_frame: {position: [0.3, 0, 0]}", "child_frame: {position: [0.1, 0, 0]}")
    return text.replace("q0: -60 deg", "q0: -90 deg").replace("q0: -100 deg", "q0: -90 deg")


def test_the_c_plant_behind_a_pipe_names_a_dead_point_and_gives_no_state_past_it(write_spec, tmp_path):
    """hil_main.c on the parallelogram, 12 V held: at its dead point the sample fails with
    the loop named, and no state is given (x is the step past the singular time, where the
    motion is not unique, and would be printed against that time)."""
    import subprocess

    from emdyn.cli.main import main

    from conftest import ROOT

    folder = tmp_path / "gen"
    assert main(["compile", str(write_spec(_parallelogram_text())), "-o", str(folder)]) == 0
    runtime = ROOT / "emdyn" / "runtime"
    exe = tmp_path / "parallelogram_hil"
    name = next(folder.glob("*_model.c")).name[:-len("_model.c")]
    subprocess.run(["cc", "-O2", "-std=c99", f"-I{runtime}", f"-DEMDYN_MODEL=emdyn_{name}_model",
                    *sorted(str(p) for p in folder.glob("*.c")),
                    *sorted(str(p) for p in runtime.glob("*.c")), str(runtime / "programs" / "hil_main.c"),
                    "-lm", "-o", str(exe)], check=True, capture_output=True)
    lines = "".join(f"{k * 0.01!r} 12\n" for k in range(1, 501))
    run = subprocess.run([str(exe)], input=lines, capture_output=True, text=True, timeout=60)
    assert run.returncode == 1
    assert "BDF_STOPPED" in run.stderr and "cut joint 'j4'" in run.stderr
    assert "state reached: none (past t = " in run.stderr.splitlines()[-1]
    assert 10 < len(run.stdout.splitlines()) < 502  # it ran some samples first


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-8])
def test_dead_point_stops_with_the_loop_named(write_spec, rtol):
    """A parallelogram four-bar (crank = rocker = 0.1 m, coupler = ground = 0.4 m) goes
    flat when the crank reaches 0 or pi: its constraint Jacobian loses rank there. Found
    whatever the step pattern: steps land near the singular time or straddle it."""
    model = emdyn.load(write_spec(_parallelogram_text()))
    sim = emdyn.compile(model)
    with pytest.raises(emdyn.SimulationError) as info:
        sim.simulate(5.0, dt=0.01, rtol=rtol, atol=1e-2 * rtol)
    err = info.value
    assert "cut joint 'j4'" in str(err) and "singular" in str(err) and err.reason.startswith("BDF_STOPPED")
    import re

    found = re.search(r"configuration at t = ([0-9.eE+-]+) s", str(err))
    t_star = float(found.group(1)) if found else err.t  # a step landed on it: "is singular" at err.t
    part = err.result
    if t_star <= part.t[-1]:
        crank = np.interp(t_star, part.t, part["j1.q"])
    else:  # past the last output time: first-order extrapolation from it
        crank = part["j1.q"][-1] + part["j1.qd"][-1] * (t_star - part.t[-1])
    # the singular time it names is where the mechanism is flat: the crank at pi (it
    # starts at pi/2, turning up), and the run stopped right after it
    assert abs(np.sin(crank)) < 1e-2, crank
    # the failure time is the singular time, and no output row lies past it (the motion
    # there is not unique)
    assert err.t == pytest.approx(t_star, rel=1e-5) and part.t[-1] <= err.t


def test_cut_joint_validation(write_spec):
    from emdyn.errors import SpecError

    text = (SPECS / "fourbar.yaml").read_text().replace("    cut: true\n", "    cut: true\n    q0: 1\n")
    with pytest.raises(SpecError, match="a cut joint has no coordinates"):
        emdyn.load(write_spec(text))
    text = (SPECS / "fourbar.yaml").read_text().replace("    cut: true\n", "")
    with pytest.raises(SpecError, match="mark one of them 'cut: true'"):
        emdyn.load(write_spec(text))


def test_loop_outputs_and_parameter_override_reassembles(loop_runs):
    res = loop_runs["fourbar", "stabilized"]
    assert {"j4.lambda.x", "j4.lambda.y", "j4.violation.position", "j4.violation.velocity"} <= set(res.output_names)
    sim = emdyn.compile(emdyn.load(SPECS / "fourbar.yaml"))
    longer = sim.simulate(0.2, dt=0.01, params={"joints.j4.parent_frame.position.x": 0.41})
    assert np.max(longer["j4.violation.position"]) < 1e-10


def test_fixed_point_returns_the_same_point_of_a_cycle_from_either_side():
    from emdyn.mechanics.assembly import fixed_point

    a, b = np.array([1.0, 2.0]), np.array([1.0, np.nextafter(2.0, 3.0)])
    flip = lambda x: b if np.array_equal(x, a) else a  # (a 2-cycle, as slider_crank's)
    assert np.array_equal(fixed_point(a, flip), a) and np.array_equal(fixed_point(b, flip), a)
    assert np.array_equal(fixed_point(b, lambda x: x), b)


def test_gram_determinant_is_lapacks_to_rounding():
    from emdyn.mechanics.closure import gram_determinant

    rng = np.random.default_rng(7)
    for m, n in ((1, 3), (2, 3), (3, 6), (6, 9)):
        J = rng.standard_normal((m, n))
        assert gram_determinant(J) == pytest.approx(np.linalg.det(J @ J.T), rel=1e-13)
    assert gram_determinant(np.zeros((2, 3))) == 0.0
    assert gram_determinant(np.array([[1.0, 0, 0], [2.0, 0, 0]])) == 0.0  # rank 1: singular


@pytest.mark.parametrize("name", [*LOOP_SPECS, "fourbar turning"])
@pytest.mark.parametrize("error", [1e-13, 1e-10])
def test_what_assembly_writes_into_the_c_does_not_depend_on_lapack(name, error, monkeypatch, write_spec):
    """The assembled q0, v0 and the loop monitor's det(J J^T) are written into the
    generated C, which must be byte-identical on every machine: with every least-squares
    step perturbed (another LAPACK build rounds differently; fourbar's q0 moved by an ulp
    before the polish to the floating-point fixed point, slider_crank's rod angle cycles
    between two doubles, and det and J J^T came from LAPACK and BLAS), all come out the
    same to the bit; also for a start with the crank turning (v0 from a projection)."""
    text = (SPECS / "fourbar.yaml").read_text()
    path = (write_spec(text.replace("    q0: 90 deg\n", "    q0: 90 deg\n    qd0: 2 rad/s\n", 1))
            if name == "fourbar turning" else SPECS / f"{name}.yaml")
    ref = emdyn.load(path)
    lstsq = np.linalg.lstsq

    def perturbed(a, b, **kwargs):
        step, *rest = lstsq(a, b, **kwargs)
        return (step * (1 + error), *rest)

    monkeypatch.setattr(np.linalg, "lstsq", perturbed)
    again = emdyn.load(path)
    assert np.array_equal(again.loops.q0, ref.loops.q0) and np.array_equal(again.loops.v0, ref.loops.v0)
    assert again.loops.gram0 == ref.loops.gram0 and np.array_equal(again.default_x0(), ref.default_x0())
    if name == "fourbar turning":
        assert np.abs(ref.loops.v0).max() > 1.0  # the projection did run
