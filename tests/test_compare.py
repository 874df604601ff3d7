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
from conftest import ROOT, SPECS
from emdyn.compare import FILES, compare, end_effector, write
from emdyn.compare_plots import FIGURES

DOCS = ROOT / "docs"


def _make_figures():
    spec = importlib.util.spec_from_file_location("make_figures", DOCS / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def studies():
    """The document's studies, computed once for this file."""
    return _make_figures().run_studies()


def test_compare_writes_every_file_with_the_signal_names(studies, tmp_path):
    cmp = studies["robot3"]
    paths = write(cmp, tmp_path / "out")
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


@pytest.mark.parametrize("key", ["robot3", "robot3_nogravity"])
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
    fresh = mf.quoted_numbers(studies)
    stored = json.loads(mf.NUMBERS.read_text())["numbers"]
    assert set(fresh) == set(stored), "regenerate with: python docs/make_figures.py"
    for key, entry in fresh.items():
        assert entry["text"] == stored[key]["text"], (key, "regenerate with: python docs/make_figures.py")
        assert entry["value"] == pytest.approx(stored[key]["value"], rel=1e-6, abs=1e-12), key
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


def test_body_poses_match_the_model_kinematics():
    from emdyn.animate import PoseEvaluator, shape_faces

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

    from emdyn.cli import main

    write(studies["robot3"], tmp_path, figures=False)
    out = tmp_path / "robot.gif"
    assert main(["animate", str(SPECS / "robot3.yaml"), "--result", str(tmp_path / FILES["csv"]), "--run", "both",
                 "--frames", "4", "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 4
    assert main(["animate", str(SPECS / "robot3.yaml"), "--result", str(tmp_path / FILES["csv"]),
                 "--out", str(out)]) == 1  # a compare CSV needs --run


def test_compare_cli(tmp_path, capsys):
    from emdyn.cli import main

    out = tmp_path / "cmp"
    assert main(["compare", str(SPECS / "robot3.yaml"), "--t-end", "0.4", "--set", "m2.bus_voltage=150",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "robot3: motor vs ideal torque, t = 0 .. 0.4 s" in printed
    assert "m2.bus_voltage" in printed and "limits reached: m2: m2.amplifier" in printed
    assert {p.name for p in out.iterdir()} == set(FILES.values()) | set(FIGURES.values())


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
