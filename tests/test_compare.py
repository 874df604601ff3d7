"""emdyn compare / animate and the seed-study document (docs/seed_studies.md).

The comparison must hold both runs on one start and one time grid, carry every signal
name under its run's prefix, and its summary must match the runs' own numbers and the
closed forms of the current-feedback driver. Every number the document quotes is
recomputed here and must match docs/seed_studies.json and appear in the text.
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

import emdyn
from emdyn.studies.comparison import FILES, compare, end_effector, rate_bodies, write
from emdyn.viz.compare import FIGURES, write_figures

from conftest import ROOT, SPECS

DOCS = ROOT / "docs"
#: How closely a fresh run must reproduce a stored value, per study (key prefix). The
#: runs are integrated to rtol = 1e-6; the robot's numbers come out the same to ~1e-7
#: across builds, the antenna's (10 s of lightly damped 4 Hz panels, sampled peaks)
#: move by up to ~1e-5 with the build (a runtime edit, a compiler), so they are held to
#: 1e-4. The texts the document quotes must match exactly in every case.
VALUE_RTOL = {"antenna": 1e-4}
DEFAULT_VALUE_RTOL = 1e-6


def _make_figures():
    spec = importlib.util.spec_from_file_location("make_figures", DOCS / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Studies(dict):
    """The document's studies, each run on first use (so a robot-only selection does not
    compile the antenna) and then kept."""

    def __missing__(self, key):
        self[key] = _make_figures().run_studies([key])[key]
        return self[key]


@pytest.fixture(scope="session")
def studies():
    """The document's studies, computed once per session (the antenna's two modes are
    compiled once)."""
    return _Studies()


@pytest.fixture(scope="session")
def antenna_numbers(studies):
    """The antenna's measured numbers (one fine-grid start-up run on the cached library)."""
    return _make_figures().antenna_numbers(studies["antenna"])


def test_compare_writes_every_file_with_the_signal_names(studies, tmp_path):
    cmp = studies["robot3"]
    paths = write(cmp, tmp_path / "out") + write_figures(cmp, tmp_path / "out")
    names = {p.name for p in paths}
    assert names == set(FILES.values()) | set(FIGURES.values())
    for p in paths:
        assert p.stat().st_size > 0
    header = (tmp_path / "out" / FILES["csv"]).read_text().splitlines()[0].split(",")
    assert header[0] == "t"
    expected = {"j1.q", "j2.qd", "j3.torque", "m1.i", "m2.v", "m3.vin", "m1.torque", "m2.shaft_torque",
                "tip.x", "tip.y", "tip.z", "energy.kinetic"}
    for run in ("motor", "ideal"):
        assert {f"{run}.{n}" for n in expected} <= set(header)
    assert "motor.m1.amplifier" in header and "ideal.m1.amplifier" not in header  # ideal has no driver
    data = np.loadtxt(tmp_path / "out" / FILES["csv"], delimiter=",", skiprows=1)
    assert data.shape == (len(cmp.motor.t), len(header))
    np.testing.assert_array_equal(data[:, header.index("motor.tip.y")], cmp.motor["tip.y"])
    np.testing.assert_array_equal(data[:, header.index("ideal.m2.torque")], cmp.ideal["m2.torque"])
    summary = json.loads((tmp_path / "out" / FILES["json"]).read_text())
    assert summary["tip"]["difference_peak"] == cmp.summary["tip"]["difference_peak"]
    assert "m2.amplifier peak 264.7 V of 340 V" in (tmp_path / "out" / FILES["text"]).read_text()


@pytest.mark.parametrize("key", ["robot3", "robot3_nogravity", "antenna"])
def test_runs_share_start_and_grid(studies, key):
    cmp = studies[key]
    nq_nv = len(cmp.ideal.state_names)
    assert cmp.motor.state_names[:nq_nv] == cmp.ideal.state_names
    np.testing.assert_array_equal(cmp.motor.t, cmp.ideal.t)
    np.testing.assert_array_equal(cmp.motor.x[0, :nq_nv], cmp.ideal.x[0, :nq_nv])
    np.testing.assert_array_equal(cmp.motor.x[0, :nq_nv], cmp.model.default_x0()[:nq_nv])
    assert np.all(cmp.motor.x[0, nq_nv:] == 0)  # currents start at zero
    for c in "xyz":
        assert cmp.motor[f"tip.{c}"][0] == cmp.ideal[f"tip.{c}"][0]
    assert end_effector(cmp.model) == "tip"


def test_summary_is_the_runs_own_numbers(studies):
    cmp = studies["robot3"]
    s = cmp.summary
    d = np.linalg.norm(np.column_stack([cmp.motor[f"tip.{c}"] - cmp.ideal[f"tip.{c}"] for c in "xyz"]), axis=1)
    assert s["tip"]["difference_peak"] == pytest.approx(d.max(), rel=1e-15)
    lim = s["motors"]["m2"]["limits"]
    assert lim["current_peak"] == np.abs(cmp.motor["m2.i"]).max()
    assert lim["voltage_peak"] == np.abs(cmp.motor["m2.amplifier"]).max()
    assert not lim["current_limit_reached"] and not lim["bus_voltage_reached"]
    assert s["limits_reached"] == []
    # the ideal run's torque is the command: N Kb V_in / R1 = 0.5 N m on 0..1 s (Eq. 15, 24)
    seg = s["motors"]["m2"]["torque"]["segments"]
    assert [round(x["command"], 12) for x in seg] == [0.5, -0.5]
    assert [(x["t0"], x["t1"]) for x in seg] == [(0.0, 1.0), (1.0, 2.0)]
    # with the bus at 150 V the amplifier saturates and the summary says so
    low = studies["robot3_bus150"].summary
    assert low["motors"]["m2"]["limits"]["bus_voltage_reached"]
    assert any(r.startswith("m2: m2.amplifier") for r in low["limits_reached"])


def test_generated_torque_follows_the_driver_closed_form(studies):
    """Current-feedback driver, inductance negligible after ~15 us: away from saturation
    ``I = (A V_in - Ka N q') / (Ra + (1 + A) R1)`` (Eq. 18 with V_t = A(V_in - R1 I) - R1 I)."""
    cmp = studies["robot3_nogravity"]
    m = cmp.model.spec.motors[0]
    d = m.driver
    r_total = m.Ra + (1 + d.gain) * d.sense_resistance
    t = cmp.motor.t
    inside = (t % 1.0 > 0.01) & (t < 2.0)  # well after each step's electrical transient
    i_closed = (d.gain * cmp.motor["m1.vin"] - m.Ka * m.gear * cmp.motor["j1.qd"]) / r_total
    np.testing.assert_allclose(cmp.motor["m1.i"][inside], i_closed[inside], rtol=0, atol=2e-7)
    an = _make_figures().analytic_numbers(cmp.model)
    assert an["static_torque"] == pytest.approx(0.5 * d.gain * d.sense_resistance / r_total, rel=1e-12)
    start = cmp.summary["motors"]["m1"]["torque"]["segments"][0]["start"]
    assert start == pytest.approx(an["static_torque"], rel=2e-3)  # near the reference at 1 ms...
    assert start < 0.5  # ...and below it: the static gain A / (Ra + (1+A) R1) is < 1 / R1


def test_doc_numbers_match_a_fresh_computation(studies):
    mf = _make_figures()
    fresh = mf.quoted_numbers(studies)  # includes the antenna's fine-grid start-up run
    stored = json.loads(mf.NUMBERS.read_text())["numbers"]
    assert set(fresh) == set(stored), "regenerate with: python docs/make_figures.py"
    for key, entry in fresh.items():
        assert entry["text"] == stored[key]["text"], (key, "regenerate with: python docs/make_figures.py")
        rel = VALUE_RTOL.get(key.split(".")[0], DEFAULT_VALUE_RTOL)
        assert entry["value"] == pytest.approx(stored[key]["value"], rel=rel, abs=1e-12), key
    assert fresh["bus150.m2.saturated"]["value"] == 1.0


def test_doc_quotes_every_number():
    mf = _make_figures()
    text = mf.DOC.read_text(encoding="utf-8")
    stored = json.loads(mf.NUMBERS.read_text())["numbers"]
    missing = [(k, v["text"]) for k, v in stored.items() if v["text"] not in text]
    assert not missing, f"docs/seed_studies.md does not quote {missing}"
    for key in mf.STUDIES:
        for fig in FIGURES.values():
            assert f"figures/{key}/{fig}" in text
            assert (DOCS / "figures" / key / fig).is_file()
    assert f"figures/antenna/{mf.STARTUP_FIGURE}" in text
    assert (DOCS / "figures" / "antenna" / mf.STARTUP_FIGURE).is_file()
    for gif in (mf.GIF, mf.ANTENNA_GIF):
        assert f"figures/{gif.name}" in text and gif.is_file()
    assert "Pending" not in text


def test_body_poses_match_the_model_kinematics():
    from emdyn.viz.animation import PoseEvaluator, shape_faces

    model = emdyn.load(SPECS / "robot3.yaml")
    poses = PoseEvaluator(model)
    rng = np.random.default_rng(7)
    for q in rng.uniform(-np.pi, np.pi, size=(5, 3)):
        ps = poses(q)
        R, o = ps[2]
        np.testing.assert_allclose(R @ np.array([0.40, 0, 0]) + o, model.forward_kinematics(q)["tip"], atol=1e-12)
        for R, _ in ps:
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        # joint 1 turns about -Y: the cylinder's rotation is exp(-q1 [e_y]x)
        c, s = np.cos(q[0]), np.sin(q[0])
        np.testing.assert_allclose(ps[0][0], [[c, 0, -s], [0, 1, 0], [s, 0, c]], atol=1e-12)
    box = shape_faces(model.spec.body("link2").shape)
    corners = np.unique(np.vstack(box).round(12), axis=0)
    assert len(box) == 6 and len(corners) == 8
    np.testing.assert_allclose(corners.min(axis=0), [0.0, -0.09, -0.08])
    np.testing.assert_allclose(corners.max(axis=0), [0.42, 0.09, 0.08])


def test_animate_cli_writes_a_gif_from_a_compare_csv(studies, tmp_path):
    pytest.importorskip("PIL")
    from PIL import Image

    from emdyn.cli.main import main

    write(studies["robot3"], tmp_path)
    out = tmp_path / "robot.gif"
    assert main(["animate", str(SPECS / "robot3.yaml"), "--result", str(tmp_path / FILES["csv"]), "--run", "both",
                 "--frames", "4", "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 4
    assert main(["animate", str(SPECS / "robot3.yaml"), "--result", str(tmp_path / FILES["csv"]),
                 "--out", str(out)]) == 1  # a compare CSV needs --run


def test_compare_cli(tmp_path, capsys):
    from emdyn.cli.main import main

    out = tmp_path / "cmp"
    assert main(["compare", str(SPECS / "robot3.yaml"), "--t-end", "0.4", "--set", "m2.bus_voltage=150",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "robot3: motor vs ideal torque, t = 0 .. 0.4 s" in printed
    assert "m2.bus_voltage" in printed and "limits reached: m2: m2.amplifier" in printed
    assert {p.name for p in out.iterdir()} == set(FILES.values()) | set(FIGURES.values())


def test_compare_cli_says_which_run_failed_and_keeps_what_ran(tmp_path, capsys):
    """fourbar.yaml's ideal run: its 12 V step as an ideal torque has no back-EMF to hold
    the crank back, which spins up past 4000 rad/s until the step size collapses at
    t = 0.18 s. The failure names the ideal run, and the motor run (complete) and the
    ideal run's trajectory up to the failure are written."""
    from emdyn.cli.main import main

    out = tmp_path / "cmp"
    assert main(["compare", str(SPECS / "fourbar.yaml"), "--t-end", "0.5", "--dt", "0.01", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("emdyn: ideal run: simulation of 'fourbar' failed: BDF_STEP_TOO_SMALL")
    assert "no comparison (summary, figures) written" in err and "warning" not in err
    assert {p.name for p in out.iterdir()} == {"motor.csv", "ideal.partial.csv"}
    motor = np.genfromtxt(out / "motor.csv", delimiter=",", names=True)
    ideal = np.genfromtxt(out / "ideal.partial.csv", delimiter=",", names=True)
    assert motor["t"][-1] == pytest.approx(0.5) and 0.1 < ideal["t"][-1] < 0.5
    assert np.abs(ideal["j1qd"]).max() > 1000 > np.abs(motor["j1qd"]).max()
    # a later run that succeeds into the same folder says those two are not its own
    assert main(["compare", str(SPECS / "fourbar.yaml"), "--t-end", "0.1", "--dt", "0.01", "--out", str(out)]) == 0
    assert "also holds ideal.partial.csv, motor.csv from an earlier run" in capsys.readouterr().err
    with pytest.raises(emdyn.ComparisonError) as info:
        compare(SPECS / "fourbar.yaml", t_end=0.5, dt=0.01)
    assert info.value.run == "ideal" and list(info.value.completed) == ["motor"]
    assert 0.1 < info.value.t < 0.5 and info.value.result.t[-1] <= info.value.t
    # the motor run's start failing (a cut joint moved out of reach) names the motor run too
    with pytest.raises(emdyn.ComparisonError, match="^motor run: cannot assemble the loop") as info:
        compare(SPECS / "fourbar.yaml", t_end=0.1, params={"joints.j4.parent_frame.position.x": 10.0})
    assert info.value.run == "motor" and info.value.completed == {} and info.value.result is None


def test_summary_text_says_n_a_for_undefined_rate_numbers(studies):
    """A run at rest has no RMS ratio and a constant rate no correlation (None in the
    summary): the text says n/a instead of failing to format."""
    from emdyn.studies.comparison import summary_text

    summary = json.loads(json.dumps(studies["antenna"].summary))
    summary["bodies"]["panel2.w_axis"].update(rms_ratio=None, correlation=None)
    line = next(s for s in summary_text(summary).splitlines() if "panel2.w_axis" in s)
    assert line.endswith("RMS ratio motor/ideal n/a, correlation n/a")

def test_ideal_voltage_needed_is_the_drivers_output():
    """The ideal run's needed voltage is compared with the bus, as the motor run's
    amplifier output is: for a current-feedback driver the amplifier must also drive the
    sense resistor, (Ra + R1) I_cmd + Ka N q' with I_cmd = V_in / R1 (Eq. 24); for a
    voltage driver it is the terminal voltage Ra I_cmd + Ka N q' with I_cmd = V_in / Ra,
    i.e. V_in itself (it said Ra I_cmd + Ka N q' for both). Checked against those closed
    forms from the spec's motor constants and the ideal run's joint rates."""
    cmp = compare(SPECS / "robot3.yaml", t_end=0.3)
    for m in cmp.model.spec.motors:
        assert m.driver.type == "current_feedback"
        r1 = m.driver.sense_resistance
        i_cmd = cmp.ideal[f"{m.name}.vin"] / r1
        needed = (m.Ra + r1) * i_cmd + m.Ka * m.gear * cmp.ideal[f"{m.joint}.qd"]
        assert np.abs(r1 * i_cmd).max() > 1e-6 * np.abs(needed).max()  # R1 I_cmd is not lost in rounding
        lim = cmp.summary["motors"][m.name]["limits"]
        assert lim["ideal_voltage_needed_peak"] == pytest.approx(np.abs(needed).max(), rel=1e-12)
    pendulum = compare(SPECS / "pendulum.yaml", t_end=0.3)
    (m,) = pendulum.model.spec.motors
    needed = pendulum.ideal["m1.vin"] + m.Ka * m.gear * pendulum.ideal[f"{m.joint}.qd"]
    lim = pendulum.summary["motors"]["m1"]["limits"]
    assert m.driver.type == "voltage"
    assert lim["ideal_voltage_needed_peak"] == pytest.approx(np.abs(needed).max(), rel=1e-12)

def test_compare_is_generic_voltage_driver_and_other_marker():
    """pendulum.yaml: a voltage driver (the bus limits the terminal voltage) and a marker
    not named tip; the ideal torque is N Kb V_in / Ra (stall current)."""
    cmp = compare(SPECS / "pendulum.yaml", t_end=0.5)
    s = cmp.summary
    assert s["tip"]["marker"] == "bob"
    lim = s["motors"]["m1"]["limits"]
    assert lim["voltage_signal"] == "m1.v"
    assert lim["voltage_peak"] == pytest.approx(np.abs(cmp.motor["m1.vin"]).max(), rel=1e-12)  # V_t = V_in
    m = cmp.model.spec.motors[0]
    np.testing.assert_allclose(cmp.ideal["m1.torque"], m.gear * m.Kb * cmp.ideal["m1.vin"] / m.Ra, rtol=1e-12)
    assert s["motors"]["m1"]["torque"]["segments"] == []  # a sine has no interval of constant command


def test_a_voltage_driver_above_its_bus_is_said_to_exceed_it():
    """A voltage driver applies V_in unlimited: 20 V on a 10 V bus exceeds it (the summary
    said it 'reached' the bus, as if limited)."""
    from emdyn.studies.comparison import summary_text

    cmp = compare(SPECS / "pendulum.yaml", t_end=0.6, params={"motors.m1.bus_voltage": 10.0})
    reached = " ".join(cmp.summary["limits_reached"])
    assert "m1.v 20 V exceeds the 10 V bus (a voltage driver applies its input unlimited" in reached
    assert "reached the 10 V bus" not in reached and "exceeds the 10 V bus" in summary_text(cmp.summary)


def test_a_motor_on_a_prismatic_joint_gives_a_force_in_newtons(write_spec):
    model = emdyn.load(write_spec("""
        format: emdyn/1
        gravity: [0, 0, 0]
        bodies: {cart: {mass: 2 kg, inertia: {xx: 1, yy: 1, zz: 1}}}
        joints: {slide: {type: prismatic, parent: world, child: cart, axis: [1, 0, 0]}}
        motors:
          m1: {catalog: be343j, joint: slide, gear: 100, driver: voltage, input: {type: step, times: [0],
                                                                                  levels: [5 V]}}
        """))
    cmp = compare(model, t_end=0.05)
    assert cmp.motor.unit("m1.torque") == cmp.motor.unit("m1.shaft_torque") == "N" == cmp.ideal.unit("m1.torque")
    assert cmp.summary["motors"]["m1"]["torque_unit"] == "N"
    from emdyn.studies.comparison import summary_text

    text = summary_text(cmp.summary)
    assert "generated force peak" in text and " N at " in text and "N*m" not in text


@pytest.mark.parametrize("gravity, up", [([0, -9.81, 0], "y"), ([0, 9.81, 0], "-y"), ([0, 0, -9.81], "z"),
                                         ([9.81, 0, 0.1], "-x"), ([0, 0, 0], "z")])
def test_animation_draws_gravity_downwards(write_spec, gravity, up):
    """The default vertical is against gravity, sign included (with gravity along +y a
    hanging pendulum was drawn pointing up), by a proper rotation of the world axes."""
    from emdyn.viz.animation import _display, _display_box, _display_labels, animate, default_up

    model = emdyn.load(write_spec(f"""
        format: emdyn/1
        gravity: {gravity}
        bodies: {{b: {{mass: 1 kg, inertia: {{xx: 1, yy: 1, zz: 1}}}}}}
        joints: {{j: {{type: revolute, parent: world, child: b, axis: [0, 0, 1]}}}}
        """))
    assert default_up(model) == up
    R = _display(np.eye(3), up)  # rows: the world axes in display coordinates
    assert np.linalg.det(R) == pytest.approx(1.0)
    g = np.asarray(gravity, dtype=float)
    if g.any():
        assert _display(g, up)[2] < 0 and abs(_display(g, up)[2]) >= np.max(np.abs(_display(g, up)[:2]))
    labels = _display_labels(up)
    for axis, row in zip("xyz", R):
        k = int(np.flatnonzero(row)[0])
        assert labels[k] == ("-" if row[k] < 0 else "") + axis
    lo, hi = _display_box(np.array([1.0, 2.0, 3.0]), 2.0, up)  # axis limits: increasing on every axis
    assert np.all(hi - lo == pytest.approx(2.0))
    with pytest.raises(ValueError, match="up must be one of x, y, z, -x, -y, -z, got 'w'"):
        animate(model, {"": (np.array([0.0, 1.0]), np.zeros((2, 1)))}, "never.gif", up="w")


def test_animation_formats_are_gif_and_mp4_only(tmp_path, capsys):
    from emdyn.cli.main import main
    from emdyn.errors import EmdynError
    from emdyn.viz.animation import pick_writer

    with pytest.raises(EmdynError, match=r"must end in \.gif or \.mp4"):
        pick_writer(tmp_path / "robot.avi", 10)
    (tmp_path / "robot.gif").write_bytes(b"keep")
    with pytest.raises(SystemExit) as info:
        main(["animate", str(SPECS / "pendulum.yaml"), "--out", str(tmp_path / "robot.png")])
    assert info.value.code == 2 and "must end in .gif or .mp4" in capsys.readouterr().err
    assert (tmp_path / "robot.gif").read_bytes() == b"keep"  # was silently overwritten by a .png request


@pytest.mark.parametrize("name", ["fourbar", "slider_crank"])
def test_compare_on_a_closed_loop_starts_both_runs_from_the_same_joints(name):
    """A closed loop's multipliers follow the motor currents in the motor layout and the
    joint rates in the ideal one: the ideal start is taken state by state by name."""
    cmp = compare(SPECS / f"{name}.yaml", t_end=0.1)
    model = cmp.model
    joints = [n for n in model.state_names if n.endswith((".q", ".qd"))]
    assert joints
    for n in joints:
        assert cmp.ideal[n][0] == cmp.motor[n][0], n
    assert cmp.motor.complete and cmp.ideal.complete


def test_compare_with_a_loop_length_override_assembles_the_start_again():
    """Moving the four-bar's ground pivot changes where its loop closes: the start is
    assembled with the override (it was the nominal one, off the constraint: the run failed
    at t = 0)."""
    params = {"joints.j4.parent_frame.position.x": 0.38}
    cmp = compare(SPECS / "fourbar.yaml", t_end=0.1, params=params)
    x0, _ = cmp.model.initial_state(params)
    names = cmp.model.state_names
    for n in (n for n in names if n.endswith(".q")):
        assert cmp.motor[n][0] == pytest.approx(x0[names.index(n)], abs=1e-12) == cmp.ideal[n][0]
    assert cmp.motor[cmp.model.state_names[1]][0] != pytest.approx(cmp.model.default_x0()[1], abs=1e-6)
    assert cmp.motor.complete and cmp.ideal.complete
    assert max(abs(cmp.motor["j4.violation.position"])) < 1e-9


def test_antenna_torque_is_the_command_less_back_emf(studies, antenna_numbers):
    """After the start, the current-feedback driver's circuit (as in Study 1) explains the
    whole generated-minus-requested torque of motor 2:
    ``N Kb (A / R - 1 / R1) V_in - N^2 Kb Ka q' / R - N Kb La I' / R``, R = Ra + (1+A) R1
    (the last term is the inductive lag, ~15 us times the torque's rate: a few mN m).
    The output I' is the integrator's, and the circuit holds to ~1e-5 of its largest term
    (A V_in = 1500 V) at rtol = 1e-6: that sets the tolerance."""
    cmp = studies["antenna"]
    m = cmp.model.spec.motors[1]
    d = m.driver
    r_total = m.Ra + (1 + d.gain) * d.sense_resistance
    t, vin, qd = cmp.motor.t, cmp.motor["m2.vin"], cmp.motor["hinge2.qd"]
    np.testing.assert_allclose(vin, 15 * np.cos(np.pi * t), atol=1e-9)
    np.testing.assert_allclose(cmp.ideal["m2.torque"], m.gear * m.Kb * 15 * np.cos(np.pi * t) / d.sense_resistance,
                               rtol=0, atol=1e-9)  # Eq. 24: 60.3 N m peak
    lag = m.gear * m.Kb * m.La * cmp.motor["der(m2.i)"] / r_total
    closed = m.gear * m.Kb * (d.gain / r_total - 1 / d.sense_resistance) * vin - antenna_numbers["emf_gain"] * qd
    diff = cmp.motor["m2.torque"] - cmp.ideal["m2.torque"]
    after = t > 1e-3
    assert 1e-3 < np.max(np.abs(lag[after])) < 1e-2
    circuit_tol = m.gear * m.Kb * 1e-5 * d.gain * 15 / r_total  # 6e-4 N m
    np.testing.assert_allclose(diff[after], (closed - lag)[after], rtol=0, atol=circuit_tol)
    assert antenna_numbers["emf_gain"] == pytest.approx(100**2 * 0.402 * 0.468 / 1010.96, rel=1e-12)
    assert antenna_numbers["command_peak"] == pytest.approx(100 * 0.402 * 1.5, rel=1e-12)
    # the first period differs most; 'similar': within 6 % of the peak after the start
    assert antenna_numbers["diff_first"] > antenna_numbers["diff_later"] > antenna_numbers["diff_last"]
    assert antenna_numbers["diff_first_percent"] < 0.06
    # the bus is reached at the start only, and the current stays far from its limit
    lim = cmp.summary["motors"]["m2"]["limits"]
    assert lim["bus_voltage_reached"] and not lim["current_limit_reached"]
    assert np.max(np.abs(cmp.motor["m2.amplifier"][t > 1e-3])) < 0.5 * lim["bus_voltage"]


def test_antenna_start_saturation_matches_the_closed_form(studies, antenna_numbers):
    """Saturated start from I = 0: I = I_sat (1 - exp(-t / tau_s)) until I reaches
    (A V_in - V_bus) / (A R1); the fine-grid run (0.5 us spacing) leaves the bus there."""
    mf = _make_figures()
    closed = mf.startup_closed_form(studies["antenna"].model)
    assert closed["amplifier_demand"] == pytest.approx(1500.0)
    assert closed["i_exit"] == pytest.approx((1500 - 340) / 1000)
    assert antenna_numbers["start_saturated_closed"] == closed["t_sat"]
    step = mf.STARTUP_SPAN / (mf.STARTUP_SAMPLES - 1)
    assert abs(antenna_numbers["start_saturated"] - closed["t_sat"]) < 2 * step
    t, amp, cur = mf.startup(studies["antenna"])
    sat = t < closed["t_sat"] - 2 * step
    np.testing.assert_allclose(cur[sat], closed["i_sat"] * (1 - np.exp(-t[sat] / closed["tau_s"])), rtol=1e-4,
                               atol=1e-7)
    assert antenna_numbers["start_saturated"] < antenna_numbers["start_settled"] < 1e-4


def test_antenna_panel_rate_is_the_sum_of_the_planar_chain(studies):
    """The motion stays in the x-z plane (every hinge and bending axis is y), so panel 2's
    absolute rate about y is the bus's body rate about y plus the relative rates of panel
    1's bending hinges and of hinge2; torsion and out-of-plane bending stay zero."""
    cmp = studies["antenna"]
    model = cmp.model
    assert rate_bodies(model) == [("hinge2", "panel2")]
    bending = [lk.joint.name for lk in model.tree.links if lk.joint.name.startswith("panel1_e")]
    for run in ("motor", "ideal"):
        res = getattr(cmp, run)
        off_plane = [res[f"{j}.qd"] for j in bending if not j.endswith("_by")] + [res["float.wx"], res["float.wz"]]
        assert np.max(np.abs(off_plane)) < 1e-9
        chain = res["float.wy"] + res["hinge2.qd"] + sum(res[f"{j}.qd"] for j in bending if j.endswith("_by"))
        np.testing.assert_allclose(cmp.signal(run, "panel2.w_axis"), chain, rtol=0, atol=1e-12)
    b = cmp.summary["bodies"]["panel2.w_axis"]
    w_m, w_i = cmp.signal("motor", "panel2.w_axis"), cmp.signal("ideal", "panel2.w_axis")
    assert b["correlation"] == pytest.approx(np.corrcoef(w_m, w_i)[0, 1], rel=1e-12)
    assert b["rms_ratio"] == pytest.approx(np.sqrt(np.mean(w_m**2) / np.mean(w_i**2)), rel=1e-12)
    assert studies["robot3"].body_rates == {"motor": {}, "ideal": {}}  # fixed base, rigid: joint rates suffice
    assert list(cmp.summary["joints"]) == ["hinge2"]  # the panels' element joints are not listed


def test_body_rate_matches_differentiated_poses(studies):
    """panel2.w_axis against the animation's poses (an independent path through the
    kinematics) differentiated along q' = G(q) v, written out here: vee(R^T dR/dt) about y.

    q' is taken from the sample's v, as w_axis is, not from the dense output's x': the
    two interpolants agree with q' = G(q) v only to the local error (2.2e-6 rad/s at
    t = 0.385 s here, rtol 1e-6), which is not what this test is about."""
    from emdyn.viz.animation import PoseEvaluator

    cmp = studies["antenna"]
    model = cmp.model
    poses = PoseEvaluator(model)
    k_body = next(k for k, lk in enumerate(model.tree.links) if lk.body.name == "panel2")
    nq, nv, h = model.tree.nq, model.tree.nv, 1e-6

    def q_rate(q, v):
        """G(q) v: a free joint's quaternion (w, x, y, z) turns at 0.5 quat (x) (0, w_body)
        (its position rate does not move R and is left zero); every other joint q' = v."""
        qd = np.zeros(nq)
        for lk in model.tree.links:
            if lk.joint.type == "free":
                (a, b, c, d), (wx, wy, wz) = q[lk.q_index + 3:lk.q_index + 7], v[lk.v_index:lk.v_index + 3]
                qd[lk.q_index + 3:lk.q_index + 7] = 0.5 * np.array(
                    [-b * wx - c * wy - d * wz, a * wx + c * wz - d * wy, a * wy + d * wx - b * wz,
                     a * wz + b * wy - c * wx])
            elif lk.nq:
                qd[lk.q_index] = v[lk.v_index]
        return qd

    assert sum(lk.joint.type == "free" for lk in model.tree.links) == 1
    w = cmp.signal("motor", "panel2.w_axis")
    for k in (1, 77, 400, 1333, 2000):
        q = cmp.motor.x[k, :nq]
        qd = q_rate(q, cmp.motor.x[k, nq:nq + nv])
        R0 = poses(q)[k_body][0]
        dR = (poses(q + h * qd)[k_body][0] - poses(q - h * qd)[k_body][0]) / (2 * h)
        skew = R0.T @ dR
        # central difference at h = 1e-6: rounding ~eps/h = 1e-10 (measured up to 1.6e-10)
        assert skew[0, 2] == pytest.approx(w[k], abs=1e-8 * max(1.0, abs(w[k])))


def test_antenna_animation_poses_and_shapes():
    from emdyn.viz.animation import PoseEvaluator, shape_faces

    model = emdyn.load(SPECS / "antenna.yaml")
    poses = PoseEvaluator(model)
    rng = np.random.default_rng(3)
    q = model.default_x0()[:model.tree.nq] + rng.normal(scale=0.05, size=model.tree.nq)
    q[3:7] /= np.linalg.norm(q[3:7])
    ps = poses(q)
    fk = model.forward_kinematics(q)
    links = model.tree.links
    for marker in ("tip", "p1_tip"):
        k = next(i for i, lk in enumerate(links) if marker in [m.name for m in lk.body.markers])
        pos = next(m.position for m in links[k].body.markers if m.name == marker)
        R, o = ps[k]
        np.testing.assert_allclose(R @ np.asarray(pos) + o, fk[marker], atol=1e-12)
    shaped = [k for k, lk in enumerate(links) if lk.body.shape is not None]
    assert len(shaped) == 1 + 2 * 10  # the bus and every lumped mass of both panels
    assert all(len(shape_faces(links[k].body.shape)) == 6 for k in shaped)
    # undeformed, the boxes of each panel span its 1840 x 640 x 100 mm from its hinge
    ps = poses(model.default_x0()[:model.tree.nq])
    for name, x0 in (("panel1", 0.6), ("panel2", 0.6 + 1.84)):
        pts = np.hstack([ps[k][0] @ f.T + ps[k][1][:, None] for k in shaped if links[k].body.name.startswith(name)
                         for f in shape_faces(links[k].body.shape)])
        np.testing.assert_allclose(pts.min(axis=1), [x0, -0.32, -0.05], atol=1e-12)
        np.testing.assert_allclose(pts.max(axis=1), [x0 + 1.84, 0.32, 0.05], atol=1e-12)


def test_compare_cli_antenna(studies, tmp_path, capsys):
    """`emdyn compare specs/antenna.yaml` from the command line (libraries cached by the
    session's studies): files, the derived body rate in the CSV and the summary."""
    from emdyn.cli.main import main

    out = tmp_path / "ant"
    assert main(["compare", str(SPECS / "antenna.yaml"), "--t-end", "0.2", "--dt", "0.01", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "antenna: motor vs ideal torque, t = 0 .. 0.2 s" in printed
    assert "panel2.w_axis (absolute, about the joint axis)" in printed
    assert "limits reached: m2: m2.amplifier 340 V reached the 340 V bus" in printed
    assert {p.name for p in out.iterdir()} == set(FILES.values()) | set(FIGURES.values())
    header = (out / FILES["csv"]).read_text().splitlines()[0].split(",")
    assert "motor.panel2.w_axis" in header and "ideal.panel2.w_axis" in header
    data = np.loadtxt(out / FILES["csv"], delimiter=",", skiprows=1)
    full = studies["antenna"]
    k = 20  # t = 0.1 s on both grids
    assert data[10, 0] == pytest.approx(full.motor.t[k])
    assert data[10, header.index("motor.panel2.w_axis")] == pytest.approx(full.signal("motor", "panel2.w_axis")[k],
                                                                           rel=1e-5, abs=1e-8)
