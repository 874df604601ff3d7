"""The seed's satellite antenna and the kernel backend (runtime/rbd.c) that makes it fast."""

from __future__ import annotations

import numpy as np
import pytest
from test_flexible import FLOATING

import emdyn
from emdyn.spec.loader import load_spec

from conftest import SPECS


@pytest.fixture(scope="session")
def antenna():
    return emdyn.load(SPECS / "antenna.yaml")


def test_antenna_model(antenna):
    spec = antenna.spec
    assert antenna.backend == "kernel"
    assert antenna.tree.nv == 6 + 1 + 2 * 27          # floating bus, hinge2, two 9-element panels
    assert [e.beam.elements for e in spec.flexible] == [9, 9]
    assert all(abs(e.first_bending - 4.0) < 4e-3 for e in spec.flexible)
    assert all(abs(sum(b.mass for b in e.bodies) - 25.0) < 1e-12 for e in spec.flexible)
    assert spec.joint("hinge1").locked and spec.gravity == (0.0, 0.0, 0.0)
    assert antenna.input_values(0.0)[1] == pytest.approx(15.0) and antenna.input_values(1.0)[1] == pytest.approx(-15.0)


@pytest.mark.parametrize("text", ["robot3", "floating"])
def test_kernel_backend_matches_symbolic(text, write_spec):
    """Same spec, two code paths: everything in CasADi C, or the mechanism in rbd.c."""
    path = SPECS / "robot3.yaml" if text == "robot3" else write_spec(FLOATING)
    spec = load_spec(path)
    runs = [emdyn.compile(emdyn.Model(spec, backend=b)).simulate(2.0, dt=0.01, rtol=1e-10, atol=1e-12)
            for b in ("symbolic", "kernel")]
    scale = np.maximum(np.max(np.abs(runs[0].x), axis=0), 1e-3)
    assert np.max(np.abs(runs[0].x - runs[1].x) / scale) < 1e-7
    # round-off differs, so the step sequences do too, but not the work
    assert abs(runs[0].solver.stats["steps"] - runs[1].solver.stats["steps"]) < 0.1 * runs[0].solver.stats["steps"]


def test_antenna_runs_10_s(antenna):
    sim = emdyn.compile(antenna)
    res = sim.simulate(10.0, dt=0.01)
    assert res.t[-1] == pytest.approx(10.0) and res.complete
    # the generated torque follows the 60 N*m cosine command (15 V -> 1.5 A -> N Kb I)
    late = res.t > 1.0
    command = 100 * 0.402 * 1.5 * np.cos(np.pi * res.t)
    assert np.max(np.abs(res["m2.torque"][late] - command[late])) < 0.1 * 60
    # internal torques only: the bus recoils, total momentum stays what it was (zero)
    ang = np.column_stack([res[f"momentum.angular.{c}"] for c in "xyz"])
    lin = np.column_stack([res[f"momentum.linear.{c}"] for c in "xyz"])
    panel_momentum = 25 * 1.84 * np.max(np.abs(res["hinge2.qd"]))
    assert np.max(np.abs(ang)) < 1e-6 * panel_momentum * 3 and np.max(np.abs(lin)) < 1e-6 * panel_momentum
    assert np.max(np.abs(res["float.wy"])) > 1e-4  # ... while really rotating
