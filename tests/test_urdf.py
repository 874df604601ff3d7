"""URDF import (issue 20) checked by Pinocchio loading the same URDF file.

Pinocchio parses URDF with urdfdom, its own reader: the mass matrix and inverse dynamics of
emdyn's model of a URDF and of Pinocchio's model of it agree at random states for the
shipped robots (UR5, Panda with its mimic finger, Solo12 on a floating base) and for every
robot of example-robot-data Pinocchio loads. A 1 s motor simulation of each shipped robot
is checked against Pinocchio's dynamics plus the motor circuit integrated by scipy's Radau.
"""

from __future__ import annotations

import importlib.metadata
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import emdyn
from emdyn.errors import SpecError
from emdyn.spec.urdf import read_urdf

from conftest import SPECS
from pinocchio_ref import UrdfMap
from test_dynamics_pinocchio import _random_state

URDFS = SPECS / "urdf"
SHIPPED = {"ur5": (URDFS / "ur5_robot.urdf", False), "panda": (URDFS / "panda.urdf", False),
           "solo12": (URDFS / "solo12.urdf", True)}
TOL = 1e-12


def _robots_folder() -> Path | None:
    """example-robot-data's robots (its wheel holds data only, under cmeel.prefix/share)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return path if path.is_dir() else None


def _pinocchio(urdf: Path, floating: bool, gravity):
    mimic = "<mimic" in urdf.read_text()
    pm = (pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer(), mimic) if floating
          else pin.buildModelFromUrdf(str(urdf), mimic))
    pm.gravity = pin.Motion(np.array(gravity, dtype=float), np.zeros(3))
    return pm


def _worst_against_pinocchio(model, pm, n, seed=1):
    """Largest relative difference of M and ID(q, v, a) over ``n`` random states."""
    data, mp = pm.createData(), UrdfMap(model, pm)
    rng = np.random.default_rng(seed)
    worst = {"M": 0.0, "ID": 0.0}
    for _ in range(n):
        q, v, a = _random_state(model, rng)
        qp = mp.q(q)
        M_pin = pin.crba(pm, data, qp)
        M_ref = mp.P.T @ (np.triu(M_pin) + np.triu(M_pin, 1).T) @ mp.P
        tau_ref = mp.tau(pin.rnea(pm, data, qp, mp.v(v), mp.v(a)))
        M, tau = model.mass_matrix(q), model.inverse_dynamics(q, v, a)
        worst["M"] = max(worst["M"], np.abs(M - M_ref).max() / max(1.0, np.abs(M_ref).max()))
        worst["ID"] = max(worst["ID"], np.abs(tau - tau_ref).max() / max(1.0, np.abs(tau_ref).max()))
    return worst


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_robot_matches_pinocchio_on_the_same_urdf(name):
    urdf, floating = SHIPPED[name]
    model = emdyn.load(SPECS / f"{name}.yaml")
    assert model.spec.motors, "the shipped robot drives its joints"
    pm = _pinocchio(urdf, floating, model.spec.gravity)
    assert pm.nv == model.tree.nv
    worst = _worst_against_pinocchio(model, pm, 20)
    assert worst["M"] < TOL and worst["ID"] < TOL, worst


def test_every_example_robot_data_urdf_pinocchio_loads_is_imported_and_agrees(tmp_path):
    robots = _robots_folder()
    if robots is None:
        pytest.skip("example-robot-data is not installed (pip install -e '.[test]')")
    compared, imported, refused = [], [], []
    for urdf in sorted(robots.glob("*/*/*.urdf")):
        try:
            pm = _pinocchio(urdf, False, (0.0, 0.0, -9.81))
        except (RuntimeError, ValueError):
            pm = None  # e.g. a mimic joint whose leader Pinocchio does not keep
        spec = tmp_path / f"{urdf.stem.replace('.', '_')}.yaml"
        # 5 links of ANYmal C, and others, violate the triangle inequality: accepted with a warning
        spec.write_text(f"format: emdyn/1\nname: r\ngravity: [0, 0, -9.81]\n"
                        f"mechanism: {{urdf: {urdf}, nonphysical_inertia: warn}}\n")
        try:
            model = emdyn.load(spec)
        except SpecError:
            if pm is None:  # refused by both: ur3.urdf is a xacro stub, alex_psyonic_hands mimics unknown joints
                refused.append(urdf.stem)
                continue
            raise
        imported.append(urdf.stem)
        if pm is None or model.tree.nv == 0:
            continue
        assert pm.nv == model.tree.nv, urdf
        worst = _worst_against_pinocchio(model, pm, 3)
        assert worst["M"] < TOL and worst["ID"] < TOL, (urdf.stem, worst)
        compared.append(urdf.stem)
    print(f"{len(compared)} compared, {len(imported)} imported, refused by both: {refused}")
    assert len(compared) >= 60 and {"panda", "solo12", "talos_reduced", "anymal", "tiago_dual"} <= set(compared), \
        compared
    assert {"romeo", "talos_full_v2"} <= set(imported) and len(refused) <= 2, (imported, refused)


def test_fixed_joint_merging_gives_the_unmerged_dynamics(write_spec):
    """The UR5's three welded frames lumped into their parents: M, ID and the marker
    positions of the merged model equal the unmerged model's to 1e-12."""
    base = f"format: emdyn/1\ngravity: [0.1, 0.2, -9.81]\nmechanism: {{urdf: {URDFS / 'panda.urdf'}}}\n" \
           "bodies: {panda_hand: {markers: {grasp: [0.0, 0.0, 0.1]}}}\n"
    merged = emdyn.load(write_spec(base, name="merged.yaml"))
    kept = emdyn.load(write_spec(base + "merge_fixed: false\n", name="kept.yaml"))
    assert len(kept.spec.bodies) - len(merged.spec.bodies) == 3  # link8, hand, and the world weld's child stays
    assert merged.tree.nv == kept.tree.nv == 8
    rng = np.random.default_rng(4)
    for _ in range(10):
        q, v, a = _random_state(merged, rng)
        np.testing.assert_allclose(merged.mass_matrix(q), kept.mass_matrix(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(merged.inverse_dynamics(q, v, a), kept.inverse_dynamics(q, v, a), rtol=0,
                                   atol=1e-12)
        fk_m, fk_k = merged.forward_kinematics(q), kept.forward_kinematics(q)
        np.testing.assert_allclose(fk_m["grasp"], fk_k["grasp"], atol=1e-14)
        # the merged frame is a marker of its own name, at the frame's origin
        np.testing.assert_allclose(fk_m["panda_hand"], fk_m["panda_link8"] if "panda_link8" in fk_m else
                                   fk_m["panda_hand"], atol=1e-14)
    assert any("merged into" in d for d in merged.spec.dropped)


def test_mimic_joint_is_an_exact_coupling_in_a_simulation():
    model = emdyn.load(SPECS / "panda.yaml")
    names = model.state_names
    assert "panda_finger_joint2.q" not in names and "panda_finger_joint1.q" in names  # one coordinate
    res = emdyn.compile(model).simulate(0.3, dt=0.01)
    np.testing.assert_array_equal(res["panda_finger_joint2.q"], res["panda_finger_joint1.q"])
    assert np.ptp(res["panda_finger_joint1.q"]) > 1e-5  # the fingers do move [m]


def _motor_reference(model, pm, t_grid):
    """The motor-driven robot as an ODE: Pinocchio's forward dynamics with each motor's
    rotor inertia N^2 J as the joint's armature, plus gear friction and the armature circuit
    (seed Eq. 13-15, 23-24; the driver's smooth saturation never engages at these voltages),
    integrated by Radau. Forward dynamics by Pinocchio's ABA; for a model with mimic joints,
    which its ABA does not take, by its CRBA and bias forces and a linear solve."""
    mp = UrdfMap(model, pm)
    nq, nv = model.tree.nq, model.tree.nv
    motors = []
    armature = np.zeros(pm.nv)
    for m in model.spec.motors:
        lk = model.tree.link_of_joint(m.joint)
        inp = m.input
        motors.append((lk.v_index, m, inp))
        armature += mp.P[:, lk.v_index] * m.gear ** 2 * m.rotor_inertia
    pm.armature = armature
    data = pm.createData()
    mimic = any(pm.joints[i].shortname() == "JointModelMimic" for i in range(1, pm.njoints))
    frictions = [(model.tree.link_of_joint(f.joint).v_index, f) for f in model.spec.force_elements]
    free = [lk for lk in model.tree.links if lk.joint.type == "free" and lk.nq]

    def rhs(t, x):
        q, v, cur = x[:nq], x[nq:nq + nv], x[nq + nv:]
        qp, vp = mp.q(q), mp.v(v)
        tau = np.zeros(nv)
        di = np.zeros(len(motors))
        for k, (vi, m, inp) in enumerate(motors):
            w = m.gear * v[vi]
            vin = inp.offset + inp.amplitude * math.sin(2 * math.pi * inp.frequency * t + inp.phase)
            u = m.driver.gain * (vin - m.driver.sense_resistance * cur[k])
            v_t = u - m.driver.sense_resistance * cur[k]
            di[k] = (v_t - m.Ra * cur[k] - m.Ka * w) / m.La
            friction = m.damping * w + m.static_friction * math.tanh(w / m.friction_smoothing)
            tau[vi] += m.gear * (m.Kb * cur[k] - friction)
        for vi, f in frictions:
            tau[vi] -= f.viscous * v[vi] + f.coulomb * math.tanh(v[vi] / f.smoothing)
        qd = v.copy() if not free else None
        if free:
            qd = np.zeros(nq)
            for lk in model.tree.links:
                if lk.nq == 1:
                    qd[lk.q_index] = v[lk.v_index]
            for lk in free:
                quat = q[lk.q_index + 3:lk.q_index + 7]
                w_b, v_b = v[lk.v_index:lk.v_index + 3], v[lk.v_index + 3:lk.v_index + 6]
                qw, qx, qy, qz = quat / np.linalg.norm(quat)
                R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                              [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                              [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
                qd[lk.q_index:lk.q_index + 3] = R @ v_b
                wx, wy, wz = w_b
                qd[lk.q_index + 3:lk.q_index + 7] = 0.5 * np.array([-qx * wx - qy * wy - qz * wz,
                                                                    qw * wx + qy * wz - qz * wy,
                                                                    qw * wy - qx * wz + qz * wx,
                                                                    qw * wz + qx * wy - qy * wx])
        if mimic:
            M = mp.P.T @ pin.crba(pm, data, qp) @ mp.P  # (armature included)
            M = np.triu(M) + np.triu(M, 1).T
            a = np.linalg.solve(M, tau - mp.tau(pin.nonLinearEffects(pm, data, qp, vp)))
        else:
            a = mp.P.T @ pin.aba(pm, data, qp, vp, mp.P @ tau)
        return np.concatenate([qd, a, di])

    x0 = np.array(model.default_x0(), dtype=float)
    sol = solve_ivp(rhs, (0.0, t_grid[-1]), x0, method="Radau", t_eval=t_grid, rtol=1e-12, atol=1e-13)
    assert sol.success, sol.message
    return sol.y[:nq].T


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_robot_motor_run_matches_pinocchio_and_radau(name):
    urdf, floating = SHIPPED[name]
    model = emdyn.load(SPECS / f"{name}.yaml")
    pm = _pinocchio(urdf, floating, model.spec.gravity)
    t = np.linspace(0.0, 1.0, 51)
    res = emdyn.compile(model).simulate(1.0, t_eval=t, rtol=1e-11, atol=1e-13)
    q_ref = _motor_reference(model, pm, t)
    q = np.column_stack([res[s.name] for s in model.states[:model.tree.nq]])
    assert np.ptp(q, axis=0).max() > 1e-3  # it moves
    assert np.abs(q - q_ref).max() < 1e-8, np.abs(q - q_ref).max()


def test_import_writes_a_spec_that_loads_to_the_same_model(tmp_path):
    out = tmp_path / "panda.yaml"
    run = subprocess.run([sys.executable, "-m", "emdyn", "import", str(URDFS / "panda.urdf"), "-o", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    text = out.read_text()
    assert text.startswith("# panda.urdf, robot 'panda'") and "mimic: {joint: panda_finger_joint1" in text
    imported = emdyn.load(out)
    direct = emdyn.load(SPECS / "panda.yaml")
    assert imported.state_names == tuple(n for n in direct.state_names if not n.startswith("m"))
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v, a = _random_state(direct, rng)
        np.testing.assert_array_equal(imported.mass_matrix(q), direct.mass_matrix(q))


def _urdf(tmp_path, body: str, name="r.urdf") -> Path:
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="r">\n{body}\n</robot>\n')
    return path


LINK = '<link name="{n}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial></link>'


def test_urdf_names_keep_hyphens_slashes_and_a_shared_link_joint_name(tmp_path, write_spec):
    urdf = _urdf(tmp_path, LINK.format(n="base") + LINK.format(n="arm-1/link") +
                 '<joint name="arm-1/link" type="continuous"><parent link="base"/><child link="arm-1/link"/>'
                 '<axis xyz="0 0 1"/><dynamics damping="0.5" friction="0.1"/></joint>')
    model = emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}}}\n"))
    assert "arm-1/link.q" in model.state_names
    assert "arm-1/link_friction.force" in model.output_names
    friction = model.spec.force_elements[0]
    assert (friction.viscous, friction.coulomb) == (0.5, 0.1)


def test_a_joint_friction_dissipates_what_the_energy_loses(write_spec, tmp_path):
    """A pendulum on a joint with viscous and Coulomb friction: the energy lost over the
    run equals the integral of the element's loss output."""
    urdf = _urdf(tmp_path, LINK.format(n="base") +
                 '<link name="rod"><inertial><origin xyz="0 0 -0.5"/><mass value="2"/>'
                 '<inertia ixx="0.02" iyy="0.02" izz="0.001"/></inertial></link>'
                 '<joint name="hinge" type="revolute"><parent link="base"/><child link="rod"/><axis xyz="1 0 0"/>'
                 '<limit lower="-3" upper="3" effort="10" velocity="5"/>'
                 '<dynamics damping="0.05" friction="0.02"/></joint>')
    model = emdyn.load(write_spec(f"format: emdyn/1\ngravity: [0, 0, -9.81]\nmechanism: {{urdf: {urdf}}}\n"
                                  "joints: {hinge: {q0: 1.0}}\n"))
    assert model.spec.joint("hinge").limits.position == (-3.0, 3.0)
    res = emdyn.compile(model).simulate(2.0, dt=1e-3, rtol=1e-10, atol=1e-12)
    energy = res["energy.kinetic"] + res["energy.potential"]
    loss = res["hinge_friction.loss"]
    dissipated = np.sum(0.5 * (loss[1:] + loss[:-1]) * np.diff(res.t))
    assert energy[0] - energy[-1] > 0.5  # it does lose energy
    assert abs((energy[0] - energy[-1]) - dissipated) < 1e-5 * (energy[0] - energy[-1])


@pytest.mark.parametrize(("body", "where", "message"), [
    ("<link name='a'>", None, "not well-formed XML"),
    (LINK.format(n="a") + LINK.format(n="b") + '<joint name="j" type="hinge"><parent link="a"/><child link="b"/>'
     '</joint>', 4, "is not a URDF joint type"),
    (LINK.format(n="a") + LINK.format(n="b b"), 4, "rename it in the URDF"),
    (LINK.format(n="a") + LINK.format(n="b") + '<joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><axis xyz="0 0 x"/></joint>', 4, "is not 3 number(s)"),
])
def test_urdf_problems_name_the_urdf_line(tmp_path, write_spec, body, where, message):
    urdf = _urdf(tmp_path, body.replace("><", ">\n<"))
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}}}\n"))
    issue = next(i for i in info.value.issues if message in i.message)
    assert issue.file == str(urdf), issue
    if where is not None:
        assert issue.line is not None and issue.line >= where, issue


def test_a_dtd_is_refused_and_no_entity_expanded(tmp_path):
    urdf = tmp_path / "lol.urdf"
    urdf.write_text('<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa">]>\n'
                    '<robot name="&a;"><link name="x"/></robot>\n')
    with pytest.raises(SpecError, match="declares a DTD"):
        read_urdf(urdf)


def test_overlay_may_add_markers_and_states_only(tmp_path, write_spec):
    spec = (f"format: emdyn/1\nmechanism: {{urdf: {URDFS / 'ur5_robot.urdf'}}}\n"
            "bodies: {forearm_link: {mass: 3}}\njoints: {elbow_joint: {q0: 0.5, axis: [1, 0, 0]}}\n"
            "motors:\n  m: {catalog: be343j, joint: elbow_jiont, gear: 10, driver: voltage, input: {type: constant, "
            "value: 1}}\n")
    with pytest.raises(SpecError) as info:
        emdyn.load(write_spec(spec))
    text = str(info.value)
    assert "bodies.forearm_link.mass: 'forearm_link' is a link of ur5_robot.urdf" in text
    assert "joints.elbow_joint.axis: 'elbow_joint' is a joint of ur5_robot.urdf" in text
    assert "motors.m.joint: unknown joint 'elbow_jiont'; did you mean 'elbow_joint'?" in text


def test_nonphysical_inertia_is_an_error_unless_accepted(tmp_path, write_spec):
    bad = ('<link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.5"/>'
           '</inertial></link><joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>')
    urdf = _urdf(tmp_path, bad)
    with pytest.raises(SpecError, match="triangle inequality"):
        emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}}}\n"))
    model = emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}, nonphysical_inertia: warn}}\n"))
    assert any("triangle inequality" in w and "accepted" in w for w in model.spec.warnings)


def test_transmission_reduction_is_the_default_gear(tmp_path, write_spec):
    urdf = _urdf(tmp_path, LINK.format(n="a") + LINK.format(n="b") +
                 '<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>'
                 '<transmission name="t"><type>transmission_interface/SimpleTransmission</type>'
                 '<joint name="j"/><actuator name="mot"><mechanicalReduction>160</mechanicalReduction></actuator>'
                 '</transmission>')
    model = emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}}}\nmotors:\n"
                                  "  m: {catalog: be343j, joint: j, driver: voltage, input: {type: constant, "
                                  "value: 0.1}}\n"))
    assert model.spec.motors[0].gear == 160.0
    assert any(d.startswith("motors.m.gear = 160") for d in model.spec.defaults)


def test_one_ka_kb_warning_for_a_catalogue_entry_on_many_joints():
    warnings = [w for w in emdyn.load(SPECS / "solo12.yaml").spec.warnings if "differs from Kb" in w]
    assert len(warnings) == 1 and "(so do m_FL_HFE, m_FL_KFE," in warnings[0], warnings


def test_urdf_joint_type_names_point_at_emdyns(write_spec):
    spec = ("format: emdyn/1\nbodies: {a: {mass: 1, inertia: {xx: 1, yy: 1, zz: 1}}}\n"
            "joints: {j: {type: continuous, parent: world, child: a, axis: [0, 0, 1]}}\n")
    with pytest.raises(SpecError, match="'continuous' is URDF's name; emdyn's joint is type: revolute"):
        emdyn.load(write_spec(spec))


def test_a_joint_that_moves_no_mass_is_named_at_check_time(tmp_path, write_spec):
    """UR5's wrist_3 link massless (and its tool frames welded to it): in ideal mode no
    rotor inertia sits on wrist_3_joint, so the spec check names the joint, its state and
    the URDF line (a warning: M and ID still exist; no simulation can start)."""
    text = (URDFS / "ur5_robot.urdf").read_text()
    start = text.index('<link name="wrist_3_link">')
    inertial = text.index("<inertial>", start)
    end = text.index("</inertial>", inertial) + len("</inertial>")
    urdf = tmp_path / "ur5_massless_wrist.urdf"
    urdf.write_text(text[:inertial] + text[end:])
    spec = f"format: emdyn/1\nmode: ideal\nmechanism: {{urdf: {urdf}}}\n"
    (warning,) = [w for w in emdyn.load(write_spec(spec)).spec.warnings if "moves no mass" in w]
    assert warning.startswith(f"{urdf}:") and ": joints.wrist_3_joint: " in warning and "wrist_3_joint.qd" in warning
    # in motor mode the motor's rotor inertia moves with the joint: nothing to warn about
    motors = ("motors:\n  m: {catalog: be343j, joint: wrist_3_joint, gear: 100, driver: voltage, input: 0.1}\n")
    model = emdyn.load(write_spec(spec.replace("mode: ideal", "mode: motor") + motors, name="motor.yaml"))
    assert not [w for w in model.spec.warnings if "moves no mass" in w]


def test_mimic_joint_in_the_kernel_backend_matches_the_symbolic_one():
    """The kernel sees the mimic finger as a coordinate of its own and the runtime maps it
    (q_full = S q + offset): the same trajectory as the symbolic backend, step for step."""
    runs = {}
    for backend in ("symbolic", "kernel"):
        model = emdyn.load(SPECS / "panda.yaml", backend=backend)
        assert model.backend == backend
        runs[backend] = emdyn.compile(model).simulate(0.5, dt=0.01, rtol=1e-10, atol=1e-12)
    s, k = runs["symbolic"], runs["kernel"]
    assert s.solver.stats["steps"] == k.solver.stats["steps"]
    for name in ("panda_joint2.q", "panda_finger_joint1.q", "panda_finger_joint2.q", "m_finger.i"):
        assert np.abs(s[name] - k[name]).max() <= 1e-12 * max(1.0, np.abs(s[name]).max()), name
    np.testing.assert_array_equal(k["panda_finger_joint2.q"], k["panda_finger_joint1.q"])


def test_joint_limits_exceeded_by_a_run_are_reported(tmp_path, write_spec):
    """A pendulum released from 1 rad swings to -1 rad: a position limit of [-0.5, 3] and a
    velocity limit below its peak rate are reported with their times; the CLI prints them."""
    from emdyn.analysis.limits import limit_violations

    urdf = _urdf(tmp_path, LINK.format(n="base") +
                 '<link name="rod"><inertial><origin xyz="0 0 -0.5"/><mass value="2"/>'
                 '<inertia ixx="0.02" iyy="0.02" izz="0.001"/></inertial></link>'
                 '<joint name="hinge" type="revolute"><parent link="base"/><child link="rod"/><axis xyz="1 0 0"/>'
                 '<limit lower="-0.5" upper="3" effort="10" velocity="3"/></joint>')
    spec = write_spec(f"format: emdyn/1\ngravity: [0, 0, -9.81]\nmechanism: {{urdf: {urdf}}}\n"
                      "joints: {hinge: {q0: 1.0}}\n")
    model = emdyn.load(spec)
    res = emdyn.compile(model).simulate(1.0, dt=1e-3)
    found = {v.quantity: v for v in limit_violations(model, res)}
    assert set(found) == {"position", "velocity"}  # no effort acts: nothing drives the joint
    pos, vel = found["position"], found["velocity"]
    q, qd = res["hinge.q"], res["hinge.qd"]
    assert pos.bound == -0.5 and pos.worst == q.min() and pos.t_first == res.t[np.argmax(q < -0.5)]
    assert abs(vel.worst) == np.abs(qd).max() > 3 and vel.bound == np.copysign(3.0, vel.worst)
    run = subprocess.run([sys.executable, "-m", "emdyn", "simulate", str(spec), "--t-end", "1"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "limit exceeded: hinge.q" in run.stdout and "beyond its position limit -0.5" in run.stdout


def test_an_optimization_task_bounds_joints_by_the_spec_limits(tmp_path):
    """UR5's URDF limits its elbow to [-pi, pi]: a task that gives the elbow no range of its
    own is bounded by it; one it gives keeps its own."""
    from emdyn.optimization.task import load_task

    spec = tmp_path / "ur5.yaml"
    spec.write_text((SPECS / "ur5.yaml").read_text().replace("urdf: urdf/ur5_robot.urdf",
                                                             f"urdf: {URDFS / 'ur5_robot.urdf'}"))
    task = tmp_path / "task.yaml"
    task.write_text("format: emdyn-task/1\nspec: ur5.yaml\noptimize:\n  horizon: 1 s\n  intervals: 10\n"
                    "  free_inputs: [m1, m2, m3, m4, m5, m6]\n  bounds: {joints: {shoulder_pan_joint: [-1, 1]}}\n"
                    "  final: {q: {elbow_joint: 0.5}, qd: rest}\n  objective: {resistive_energy: 1}\n")
    bounds = load_task(task).bounds.joints
    assert bounds["shoulder_pan_joint"] == (-1.0, 1.0)
    assert bounds["elbow_joint"] == (-np.pi, np.pi) or np.allclose(bounds["elbow_joint"], (-3.14159265359,
                                                                                           3.14159265359))


PLANAR = ('<link name="ground"/>'
          '<link name="cart"><inertial><origin xyz="0.1 -0.05 0.02" rpy="0.3 0.1 -0.2"/><mass value="3"/>'
          '<inertia ixx="0.2" iyy="0.3" izz="0.25" ixy="0.01" ixz="-0.02" iyz="0.015"/></inertial></link>'
          '<link name="arm"><inertial><origin xyz="0.3 0 0"/><mass value="1.2"/>'
          '<inertia ixx="0.01" iyy="0.04" izz="0.045" ixy="0" ixz="0" iyz="0"/></inertial></link>'
          '<joint name="base" type="planar"><parent link="ground"/><child link="cart"/>'
          '<origin xyz="0.2 0.1 0.3" rpy="0 0 0.4"/><axis xyz="0 0 1"/></joint>'
          '<joint name="shoulder" type="revolute"><parent link="cart"/><child link="arm"/><axis xyz="0 1 0"/>'
          '<origin xyz="0.1 0 0.2"/><limit lower="-2" upper="2" effort="10" velocity="3"/></joint>')


def test_a_planar_joint_matches_pinocchios(tmp_path, write_spec):
    """A planar base (x, y in the plane, rotation about its normal) under an arm: emdyn's
    three joints against Pinocchio's JointModelPlanar of the same URDF. Pinocchio's planar
    velocity is in the moving frame, v_pin = J(theta) v with J = diag(R(theta)^T, 1), so
    M = J^T M_pin J and ID = J^T ID_pin(q, J v, J a + J' v)."""
    urdf = _urdf(tmp_path, PLANAR)
    model = emdyn.load(write_spec(f"format: emdyn/1\ngravity: [0.3, -0.2, -9.81]\nmechanism: {{urdf: {urdf}}}\n"))
    names = model.state_names
    assert names[:4] == ("base_x.q", "base_y.q", "base.q", "shoulder.q")
    assert not [w for w in model.spec.warnings if "massless" in w]
    pm = _pinocchio(urdf, False, model.spec.gravity)
    assert [pm.joints[i].shortname() for i in range(1, pm.njoints)] == ["JointModelPlanar", "JointModelRY"]
    data = pm.createData()
    rng = np.random.default_rng(11)
    for _ in range(20):
        q, v, a = _random_state(model, rng)
        x, y, th, phi = q
        c, s_ = np.cos(th), np.sin(th)
        Rt = np.array([[c, s_], [-s_, c]])
        J = np.zeros((4, 4))
        J[:2, :2], J[2, 2], J[3, 3] = Rt, 1.0, 1.0
        Jdot_v = np.zeros(4)
        Jdot_v[:2] = v[2] * np.array([[-s_, c], [-c, -s_]]) @ v[:2]
        qp = np.array([x, y, c, s_, phi])
        M_pin = pin.crba(pm, data, qp)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(model.mass_matrix(q), J.T @ M_pin @ J, rtol=0, atol=1e-12)
        tau_pin = pin.rnea(pm, data, qp, J @ v, J @ a + Jdot_v)
        np.testing.assert_allclose(model.inverse_dynamics(q, v, a), J.T @ tau_pin, rtol=0, atol=1e-12)


def test_review_findings_stay_fixed(tmp_path, write_spec):
    """A dotted body name's inertia override is checked whole; a newline in a robot's name
    stays in the imported spec's comment; a spec's velocity limit keeps the URDF's position
    limit; a <mass/> without value is named; a FIFO is refused without blocking."""
    import os

    from emdyn.spec.urdf import spec_text

    urdf = _urdf(tmp_path, LINK.format(n="base") + LINK.format(n="link_8.0") +
                 '<joint name="j" type="revolute"><parent link="base"/><child link="link_8.0"/><axis xyz="0 0 1"/>'
                 '<limit lower="-1" upper="1" effort="5" velocity="2"/></joint>')
    overlay = "joints: {j: {limits: {velocity: 1}}}\n"
    model = emdyn.load(write_spec(f"format: emdyn/1\nmechanism: {{urdf: {urdf}}}\n{overlay}"))
    with pytest.raises(ValueError, match="triangle inequality"):
        model.parameter_vector({"bodies.link_8.0.inertia.xx": 5.0})
    assert model.spec.joint("j").limits == type(model.spec.joint("j").limits)((-1.0, 1.0), 1.0, 5.0)
    evil = _urdf(tmp_path, LINK.format(n="a"), name="evil.urdf")
    evil.write_text(evil.read_text().replace('name="r"', 'name="r&#10;mode: ideal&#10;#"'))
    text = spec_text(read_urdf(evil))
    assert "\nmode: ideal" not in text and "robot 'r?mode: ideal?#'" in text
    nomass = _urdf(tmp_path, '<link name="a"><inertial><mass/><inertia ixx="1" iyy="1" izz="1"/></inertial></link>',
                   name="nomass.urdf")
    with pytest.raises(SpecError, match="<mass> has no value attribute"):
        read_urdf(nomass)
    fifo = tmp_path / "pipe.urdf"
    os.mkfifo(fifo)
    with pytest.raises(SpecError, match="not a regular file"):
        read_urdf(fifo)


def test_a_mimic_leader_on_a_massless_link_moves_its_followers_mass(tmp_path, write_spec):
    """The leader's coordinate also moves what its mimic joints carry: no 'moves no mass'
    warning, and the model starts (the mass matrix is not singular)."""
    urdf = _urdf(tmp_path, '<link name="base"/><link name="dummy"/>' + LINK.format(n="finger") +
                 '<joint name="lead" type="prismatic"><parent link="base"/><child link="dummy"/><axis xyz="1 0 0"/>'
                 '</joint><joint name="follow" type="prismatic"><parent link="base"/><child link="finger"/>'
                 '<axis xyz="0 1 0"/><mimic joint="lead" multiplier="-1"/></joint>')
    model = emdyn.load(write_spec(f"format: emdyn/1\nmode: ideal\nmechanism: {{urdf: {urdf}}}\n"))
    assert not [w for w in model.spec.warnings if "moves no mass" in w]
    assert model.mass_matrix(np.zeros(1))[0, 0] == pytest.approx(1.0)


def test_your_robot_in_three_commands(tmp_path):
    """README, "Your robot": import, check and simulate with a plot, as a user types them; a
    start outside a joint's limits is warned about at check time."""
    spec, png = tmp_path / "my_robot.yaml", tmp_path / "my_robot.png"
    cmds = [["import", str(URDFS / "ur5_robot.urdf"), "-o", str(spec)], ["check", str(spec)],
            ["simulate", str(spec), "--t-end", "0.5", "--plot", str(png)]]
    runs = [subprocess.run([sys.executable, "-m", "emdyn", *c], capture_output=True, text=True, timeout=300)
            for c in cmds]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    assert "7 bodies, 7 joints, 6 DOF" in runs[1].stdout and png.stat().st_size > 10_000
    text = spec.read_text().replace("elbow_joint:\n", "elbow_joint:\n    q0: 4.0\n", 1)
    assert "q0: 4.0" in text
    spec.write_text(text)
    warnings = emdyn.load(spec).spec.warnings
    assert any("joints.elbow_joint.q0" in w and "outside the joint's position limits [-3.14159, 3.14159]" in w
               for w in warnings), warnings
