"""emdyn's recursive Newton-Euler residual against Pinocchio, an independent implementation.

Mass matrix, Coriolis/centrifugal bias and gravity of robot3 at seeded random
configurations to 1e-12, and the same on a mixed tree (free base, prismatic and revolute
joints with rotated joint frames, a locked joint, off-centre inertias).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import emdyn

from conftest import SPECS
from pinocchio_ref import build, from_pin_tau, to_pin, velocity_map

N_SAMPLES = 20
TOL = 1e-12

MIXED_TREE = """
format: emdyn/1
gravity: [0.3, -9.81, 1.2]
bodies:
  base:
    mass: 7
    com: [0.05, -0.02, 0.1]
    inertia: {xx: 0.4, yy: 0.5, zz: 0.3, xy: 0.01, xz: -0.02, yz: 0.03}
  slider:
    mass: 2
    shape: {type: box, size: [0.3, 0.1, 0.05], center: [0.1, 0, 0]}
  arm:
    mass: 1.5
    com: [0.2, 0.01, -0.03]
    inertia: {xx: 0.01, yy: 0.04, zz: 0.045, xy: 0.002}
  held:
    mass: 0.7
    shape: {type: sphere, radius: 0.05, center: [0.02, 0.03, 0]}
  hand:
    mass: 0.4
    shape: {type: cylinder, radius: 0.03, length: 0.2, axis: z, center: [0, 0, 0.1]}
joints:
  float:
    type: free
    parent: world
    child: base
    parent_frame: {position: [0.1, 0.2, 0.3], rpy: [0.1, -0.2, 0.3]}
  slide:
    type: prismatic
    parent: base
    child: slider
    axis: [1, 1, 0]
    parent_frame: {position: [0.2, 0, 0.1], rpy: [0, 0.4, 0]}
    child_frame: {position: [-0.05, 0, 0]}
  elbow:
    type: revolute
    parent: slider
    child: arm
    axis: [0, 0.6, 0.8]
    parent_frame: {position: [0.3, 0.05, 0], quaternion: [0.9, 0.1, 0.3, -0.2]}
    child_frame: {position: [0.02, -0.01, 0.03], rpy: [0.5, 0.1, -0.7]}
  weld:
    type: fixed
    parent: arm
    child: held
    parent_frame: {position: [0.4, 0, 0], rpy: [0, 0, 1.0]}
  wrist:
    type: revolute
    parent: held
    child: hand
    axis: [1, 0, 0]
    parent_frame: {position: [0.05, 0, 0]}
    locked: true
    q0: 0.3
"""


def _random_state(model, rng):
    nq, nv = model.tree.nq, model.tree.nv
    q = rng.uniform(-np.pi, np.pi, nq)
    for lk in model.tree.links:
        if lk.joint.type == "free" and lk.nq:
            quat = rng.normal(size=4)
            q[lk.q_index + 3:lk.q_index + 7] = quat / np.linalg.norm(quat)
    return q, rng.normal(size=nv), rng.normal(size=nv)


def _compare(model, seed):
    pm = build(model)
    data = pm.createData()
    P = velocity_map(model)
    rng = np.random.default_rng(seed)
    worst = {"M": 0.0, "bias": 0.0, "gravity": 0.0, "rnea": 0.0}
    for _ in range(N_SAMPLES):
        q, v, a = _random_state(model, rng)
        qp, vp, ap = to_pin(model, pm, q, v, a)
        M_pin = pin.crba(pm, data, qp)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        M_ref = P.T @ M_pin @ P
        M = model.mass_matrix(q)
        zero = np.zeros(model.tree.nv)
        g_ref = from_pin_tau(model, pin.computeGeneralizedGravity(pm, data, qp))
        b_ref = from_pin_tau(model, pin.nonLinearEffects(pm, data, qp, vp)) - g_ref
        tau_ref = from_pin_tau(model, pin.rnea(pm, data, qp, vp, ap))
        g = model.inverse_dynamics(q, zero, zero)
        b = model.inverse_dynamics(q, v, zero) - g
        tau = model.inverse_dynamics(q, v, a)
        scale = max(1.0, np.abs(M_ref).max())
        worst["M"] = max(worst["M"], np.abs(M - M_ref).max() / scale)
        worst["gravity"] = max(worst["gravity"], np.abs(g - g_ref).max() / max(1.0, np.abs(g_ref).max()))
        worst["bias"] = max(worst["bias"], np.abs(b - b_ref).max() / max(1.0, np.abs(b_ref).max()))
        worst["rnea"] = max(worst["rnea"], np.abs(tau - tau_ref).max() / max(1.0, np.abs(tau_ref).max()))
    return worst


def test_robot3_matches_pinocchio():
    model = emdyn.load(SPECS / "robot3.yaml")
    worst = _compare(model, seed=1)
    assert all(err < TOL for err in worst.values()), worst


def test_mixed_tree_matches_pinocchio(write_spec):
    model = emdyn.load(write_spec(MIXED_TREE))
    assert model.tree.nv == 6 + 1 + 1  # free base, slide, elbow; weld fixed, wrist locked
    worst = _compare(model, seed=2)
    assert all(err < TOL for err in worst.values()), worst


def test_mass_matrix_is_the_jacobian_of_inverse_dynamics():
    model = emdyn.load(SPECS / "robot3.yaml")
    rng = np.random.default_rng(3)
    q, v, a = _random_state(model, rng)
    M = model.mass_matrix(q)
    base = model.inverse_dynamics(q, v, np.zeros(3))
    np.testing.assert_allclose(model.inverse_dynamics(q, v, a) - base, M @ a, rtol=1e-12, atol=1e-12)
    assert np.allclose(M, M.T, atol=1e-14) and np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0], [0.3, -0.5, 1.1]])
def test_robot3_tip_position(q):
    """Forward kinematics against the frame description of the spec, by hand."""
    model = emdyn.load(SPECS / "robot3.yaml")
    q1, q2, q3 = q
    # planar arm in the rotating j1 plane: joints 2 and 3 about +Z, joint 1 about -Y
    r = 0.42 * np.cos(q2) + 0.40 * np.cos(q2 + q3)
    h = 0.4 + 0.42 * np.sin(q2) + 0.40 * np.sin(q2 + q3)
    # rotation about -Y by q1 maps +X to (cos q1, 0, sin q1)
    expected = np.array([r * np.cos(q1), h, r * np.sin(q1)])
    np.testing.assert_allclose(model.forward_kinematics(q)["tip"], expected, atol=1e-14)
