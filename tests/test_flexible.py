"""Flexible beams (lumped masses + elastic hinges), calibration, and the floating base."""

from __future__ import annotations

import numpy as np
import pytest

import emdyn
from emdyn.spec import flexible as fx

# Euler-Bernoulli cantilever: beta_i L (clamped-free)
BETA_L = (1.8751040687, 4.6940911330, 7.8547574382)
PANEL = {"length": 1.84, "width": 0.64, "thickness": 0.1, "mass": 25.0}


def _bending_y(freqs, shapes, count=3):
    return [freqs[i] for i in range(len(freqs)) if (shapes[1::3, i] ** 2).sum() > 0.5 * (shapes[:, i] ** 2).sum()][
        :count]


def test_cantilever_converges_to_euler_bernoulli():
    EI = 1.0e4
    stiff = (EI, 40 * EI, 1.4 * EI)
    rho_a = PANEL["mass"] / PANEL["length"]
    theory = np.array([b**2 / (2 * np.pi * PANEL["length"] ** 2) * np.sqrt(EI / rho_a) for b in BETA_L])
    errors = []
    for n in (4, 8, 16, 32):
        beam = fx.FlexibleBeam("p", elements=n, stiffness=stiff, **PANEL)
        f, shapes = fx.modal_frequencies(*fx.clamped_matrices(beam, stiff))
        errors.append(np.abs(np.array(_bending_y(f, shapes)) / theory - 1))
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0), errors          # every mode converges monotonically
    assert errors[-1, 0] < 2e-3 and errors[-1, 1] < 1e-2, errors  # n = 32: 0.16 % and 0.9 %
    # second order for the first mode: halving l cuts the error by > 3x
    assert errors[1, 0] / errors[2, 0] > 3 and errors[2, 0] / errors[3, 0] > 2.5


def test_torsion_converges():
    stiff = (1.0e4, 4.0e5, 1.4e4)
    rot_inertia = PANEL["mass"] / PANEL["length"] * (PANEL["width"] ** 2 + PANEL["thickness"] ** 2) / 12
    f_t = 1 / (4 * PANEL["length"]) * np.sqrt(stiff[2] / rot_inertia)
    beam = fx.FlexibleBeam("p", elements=16, stiffness=stiff, **PANEL)
    f, shapes = fx.modal_frequencies(*fx.clamped_matrices(beam, stiff))
    tors = [f[i] for i in range(len(f)) if (shapes[0::3, i] ** 2).sum() > 0.5 * (shapes[:, i] ** 2).sum()]
    assert abs(tors[0] / f_t - 1) < 1e-3



@pytest.mark.parametrize("n", [1, 4, 9, 32])
def test_lowest_bending_frequency_matches_lapack(n):
    """The plain-float power iteration against LAPACK on the full coupled problem, for a
    flap-soft and (swapped) a chord-soft section. LAPACK's relative error in the lowest
    eigenvalue of L^-1 K L^-T grows with its spread (4e-11 at n = 32), so the reference is
    the largest eigenvalue of K^-1/2 M K^-1/2, which is 1/w1^2 accurate to rounding; the
    mode shapes say the lowest mode is a bending one."""
    for stiff in ((1.0e4, 4.0e5, 1.4e4), (4.0e5, 1.0e4, 1.4e4)):
        beam = fx.FlexibleBeam("p", elements=n, stiffness=stiff, **PANEL)
        M, K = fx.clamped_matrices(beam, stiff)
        # the decoupling it relies on: the cross blocks of M between the axes are exact zeros
        for a, b in ((0, 1), (0, 2), (1, 2)):
            assert not M[a::3, b::3].any()
        f, shapes = fx.modal_frequencies(M, K)
        assert (shapes[0::3, 0] ** 2).sum() < 0.5 * (shapes[:, 0] ** 2).sum()  # not torsion
        k_half = np.diag(1 / np.sqrt(np.diag(K)))
        w1 = 1 / np.sqrt(np.linalg.eigvalsh(k_half @ M @ k_half)[-1])
        assert fx.lowest_bending_frequency(M, K) == pytest.approx(w1 / (2 * np.pi), rel=1e-13)


def test_expansion_numbers_do_not_depend_on_lapack(monkeypatch):
    """What reaches the generated C (springs, dampers, masses) must be the same on every
    machine: with numpy's eigen-solver perturbed by 1e-9, as another LAPACK build could be
    (by 5e-12 measured), the expansion's numbers are unchanged to the bit."""
    beam = fx.FlexibleBeam("p", elements=9, first_frequency=4.0, damping_ratio=0.005, **PANEL)
    reference = fx.expand(beam)
    eigh = np.linalg.eigh

    def perturbed(a, *args, **kwargs):
        w, v = eigh(a, *args, **kwargs)
        return w * (1 + 1e-9), v

    monkeypatch.setattr(np.linalg, "eigh", perturbed)
    again = fx.expand(beam)
    assert again.frequencies != reference.frequencies  # the perturbation does reach numpy's path
    assert again.springs == reference.springs and again.bodies == reference.bodies
    assert again.stiffness == reference.stiffness and again.first_bending == reference.first_bending
    assert reference.first_bending == pytest.approx(4.0, rel=1e-14)

CLAMPED = """
format: emdyn/1
bodies:
  panel:
    flexible: {length: 1840 mm, width: 640 mm, thickness: 100 mm, mass: 25 kg, elements: ELEMENTS,
               first_frequency: 4 Hz, damping_ratio: ZETA}
    markers: {tip: [1.84, 0, 0], mid: [0.92, 0.32, 0]}
joints:
  clamp: {type: fixed, parent: world, child: panel}
"""


def test_calibration_gives_4_hz_in_the_multibody_model(write_spec):
    """The calibration (numpy, emdyn.spec.flexible) against emdyn's own multibody model
    of the same clamped panel: mass matrix from recursive Newton-Euler, springs from the
    parameter table."""
    model = emdyn.load(write_spec(CLAMPED.replace("ELEMENTS", "9").replace("ZETA", "0")))
    (exp,) = model.spec.flexible
    assert exp.beam.elements == 9 and len(exp.node_bodies) == 10 and len(exp.joints) == 27
    M = model.mass_matrix(np.zeros(model.tree.nq))
    M_ref, K_ref = fx.clamped_matrices(exp.beam, exp.stiffness)
    np.testing.assert_allclose(M, M_ref, rtol=1e-12, atol=1e-12 * np.abs(M_ref).max())
    table = dict(zip(model.parameters.names, model.parameters.values))
    K = np.diag([table[f"force_elements.{lk.joint.name}_k.stiffness"] for lk in model.tree.links if lk.nv])
    np.testing.assert_allclose(K, K_ref, rtol=1e-12)
    f, shapes = fx.modal_frequencies(M, K)
    assert abs(_bending_y(f, shapes)[0] - 4.0) < 4e-3   # 0.1 %
    assert abs(exp.first_bending - 4.0) < 1e-9
    tip = model.forward_kinematics(np.zeros(model.tree.nq))
    np.testing.assert_allclose(tip["tip"], [1.84, 0, 0], atol=1e-14)
    np.testing.assert_allclose(tip["mid"], [0.92, 0.32, 0], atol=1e-14)


def test_structural_damping_energy_balance(write_spec):
    """A 3-element panel released from a bent shape: the springs' stored energy leaves
    through the structural dampers, and the balance closes."""
    from test_simulate import _energy_residual

    text = CLAMPED.replace("ELEMENTS", "3").replace("ZETA", "0.02")
    model = emdyn.load(write_spec(text))
    x0 = model.default_x0()
    names = model.state_names
    # flap bending only: its modes (~4, 25, 70 Hz) are resolved by the 0.1 ms quadrature
    # grid; the in-plane and torsion modes (hundreds of Hz) would need a finer one
    x0[names.index("panel_e1_by.q")] = 0.02
    x0[names.index("panel_e2_by.q")] = -0.01
    sim = emdyn.compile(model)
    res = sim.simulate(2.0, t_eval=np.linspace(0, 2, 20001), rtol=1e-9, atol=1e-12, x0=x0)
    e = res["energy.kinetic"] + res["energy.potential"]
    assert e[-1] < 0.5 * e[0]  # damping at work
    assert _energy_residual(res, model) < 1e-6


FLOATING = """
format: emdyn/1
gravity: [0, 0, 0]
bodies:
  base: {mass: 40, com: [0.02, -0.01, 0.03], inertia: {xx: 2, yy: 3, zz: 2.5, xy: 0.1}}
  arm: {mass: 3, shape: {type: box, size: [0.6, 0.1, 0.05], center: [0.3, 0, 0]}}
  hand: {mass: 1, shape: {type: rod, length: 0.3 m, axis: x, center: [0.15, 0, 0]}}
joints:
  float: {type: free, parent: world, child: base, qd0: [0.01, -0.02, 0.03, 0.1, 0, -0.05]}
  shoulder: {type: revolute, parent: base, child: arm, axis: [0, 0.6, 0.8],
             parent_frame: {position: [0.5, 0.1, 0], rpy: [0.2, 0, 0.1]}}
  elbow: {type: revolute, parent: arm, child: hand, axis: [1, 0, 0],
          parent_frame: {position: [0.6, 0, 0]}}
motors:
  m1: {catalog: be343j, joint: shoulder, gear: 50, driver: voltage, input: "10*sin(3*t)"}
  m2: {catalog: be343j, joint: elbow, gear: 20, driver: voltage, input: {type: step, times: [0.5], levels: [-6 V]}}
"""


def test_floating_base_conserves_momentum(write_spec):
    """Zero gravity, only internal motor torques: linear and angular momentum of the
    whole system stay constant to 1e-9 relative over the run."""
    model = emdyn.load(write_spec(FLOATING))
    res = emdyn.compile(model).simulate(3.0, dt=0.01, rtol=1e-10, atol=1e-12)
    lin = np.column_stack([res[f"momentum.linear.{c}"] for c in "xyz"])
    ang = np.column_stack([res[f"momentum.angular.{c}"] for c in "xyz"])
    # scale: the largest momentum any single part carries during the run
    arm_speed = np.max(np.abs(res["shoulder.qd"])) * 0.6 * 3
    scale_l = max(np.linalg.norm(lin[0]), arm_speed)
    scale_a = max(np.linalg.norm(ang[0]), arm_speed * 0.6)
    assert np.max(np.linalg.norm(lin - lin[0], axis=1)) < 1e-9 * scale_l
    assert np.max(np.linalg.norm(ang - ang[0], axis=1)) < 1e-9 * scale_a
    assert np.max(np.abs(res["shoulder.qd"])) > 0.05  # the arm really moves the base
    quat = np.column_stack([res[f"float.{c}"] for c in ("qw", "qx", "qy", "qz")])
    assert np.max(np.abs(np.linalg.norm(quat, axis=1) - 1)) < 1e-6


def test_flexible_spec_errors(write_spec):
    from emdyn.errors import SpecError

    bad = CLAMPED.replace("ELEMENTS", "0").replace("ZETA", "0")
    with pytest.raises(SpecError, match="elements must be a whole number"):
        emdyn.load(write_spec(bad))
    bad = CLAMPED.replace("ELEMENTS", "4").replace("ZETA", "0").replace("first_frequency: 4 Hz",
                                                                         "first_frequency: 4 Hz, stiffness: {}")
    with pytest.raises(SpecError, match="either 'stiffness'"):
        emdyn.load(write_spec(bad))
