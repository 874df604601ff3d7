"""The C rigid-body kernel (emdyn/runtime/rbd.c) against emdyn's symbolic mechanics.

ID, the mass matrix, the exact partials dID/dq, dID/dv (CasADi jacobians of
``model.mechanism.inverse_dynamics``), the kinematic rows and their Jacobians, marker positions and body
energies, at seeded random states on robot3, on the mixed tree of
test_dynamics_pinocchio (free base, prismatic and revolute joints with rotated frames,
a weld, a locked joint) and on random trees with free joints in mid-tree. Quaternions
are deliberately not unit: the kernel must differentiate through the normalisation.
"""

from __future__ import annotations

import ctypes as C
import subprocess

import casadi as ca
import numpy as np
import pytest

import emdyn
from emdyn.codegen.rbd_tables import derivative_pattern, tables_from_dae, to_c
from emdyn.mechanics import dynamics as dyn
from emdyn.runtime.rbd_binding import BUILD_FLAGS, RUNTIME, RbdKernel, build_library

from conftest import ROOT, SPECS
from test_dynamics_pinocchio import MIXED_TREE

N_STATES = 8
TOL = 1e-12
HARNESS = ROOT / "tests" / "c" / "rbd_harness.c"
RANDOM_SEEDS = (11, 12, 13, 14)
RANDOM_LINKS = 9


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return build_library(tmp_path_factory.mktemp("rbd") / "librbd.so", extra_sources=[HARNESS])


def _rpy(rng, scale=1.0):
    return [float(x) for x in rng.uniform(-scale, scale, 3)]


def random_tree_spec(seed: int, n: int = RANDOM_LINKS) -> str:
    """YAML of a random tree: mixed joint types, rotated frames, off-centre inertias,
    markers, gravity off the axes."""
    rng = np.random.default_rng(seed)
    lines = ["format: emdyn/1", f"gravity: {_rpy(rng, 10.0)}", "bodies:"]
    for i in range(n):
        # principal moments of a random box (so the triangle inequality holds), rotated
        a, b, c = rng.uniform(0.05, 0.5, 3)
        mass = float(rng.uniform(0.3, 5.0))
        d = mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia = Q @ np.diag(d) @ Q.T
        ent = {"xx": inertia[0, 0], "yy": inertia[1, 1], "zz": inertia[2, 2], "xy": inertia[0, 1],
               "xz": inertia[0, 2], "yz": inertia[1, 2]}
        lines += [f"  b{i}:", f"    mass: {mass}", f"    com: {_rpy(rng, 0.3)}",
                  "    inertia: {" + ", ".join(f"{k}: {float(v)}" for k, v in ent.items()) + "}"]
        if i % 3 == 2:
            lines.append(f"    markers: {{mk{i}: {_rpy(rng, 0.4)}}}")
    lines.append("joints:")
    kinds = ["revolute", "prismatic", "free", "fixed", "locked_revolute", "locked_prismatic"]
    weights = np.array([0.4, 0.2, 0.12, 0.1, 0.1, 0.08])
    for i in range(n):
        parent = "world" if i == 0 else (f"b{int(rng.integers(0, i))}" if rng.random() < 0.8 else "world")
        kind = "free" if i == 0 else str(rng.choice(kinds, p=weights))
        jtype = kind.replace("locked_", "")
        lines += [f"  j{i}:", f"    type: {jtype}", f"    parent: {parent}", f"    child: b{i}",
                  f"    parent_frame: {{position: {_rpy(rng, 0.5)}, rpy: {_rpy(rng)}}}"]
        if jtype in ("revolute", "prismatic"):
            lines += [f"    axis: {_rpy(rng)}",
                      f"    child_frame: {{position: {_rpy(rng, 0.2)}, rpy: {_rpy(rng)}}}"]
        elif jtype == "fixed":
            lines.append(f"    child_frame: {{position: {_rpy(rng, 0.2)}, rpy: {_rpy(rng)}}}")
        if kind.startswith("locked"):
            lines += ["    locked: true", f"    q0: {float(rng.uniform(-1, 1))}"]
    return "\n".join(lines) + "\n"


def random_state(model, rng):
    """q, v, a with every quaternion of norm between 0.5 and 2 (not normalised)."""
    nq, nv = model.tree.nq, model.tree.nv
    q = rng.uniform(-np.pi, np.pi, nq)
    for lk in model.tree.links:
        if lk.joint.type == "free" and lk.nq:
            quat = rng.normal(size=4)
            q[lk.q_index + 3:lk.q_index + 7] = quat / np.linalg.norm(quat) * rng.uniform(0.5, 2.0)
    return q, rng.normal(size=nv), rng.normal(size=nv)


def _rel(x, ref):
    x, ref = np.asarray(x), np.asarray(ref)
    if ref.size == 0:
        return 0.0
    return float(np.abs(x - ref).max() / max(1.0, np.abs(ref).max()))


class Reference:
    """emdyn's CasADi mechanics of one model: ID, M and the partials of ID."""

    def __init__(self, model):
        nq, nv, np_ = model.tree.nq, model.tree.nv, len(model.parameters)
        q, v, a, p = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv), ca.SX.sym("p", np_)
        tau = model.mechanism.inverse_dynamics(q, v, a, p)
        self.partials = ca.Function("partials", [q, v, a, p], [ca.jacobian(tau, q), ca.jacobian(tau, v)])
        qd = ca.SX.sym("qd", nq)
        kin = dyn.kinematic_rows(model.tree, q, v, qd)
        self.kin = ca.Function("kin", [q, v, qd], [kin, ca.jacobian(kin, q), ca.jacobian(kin, v)])


def _compare(lib, model, seed):
    """Worst relative errors of the kernel against the CasADi model over N_STATES states."""
    kern, ref = RbdKernel(lib, tables_from_dae(model.dae)), Reference(model)
    rng = np.random.default_rng(seed)
    p = model.parameter_vector()
    worst = dict.fromkeys(("id", "id_deriv_pass", "M", "M_deriv_pass", "dq", "dv", "kin", "kin_dq", "kin_dv"),
                          0.0)
    for _ in range(N_STATES):
        q, v, a = random_state(model, rng)
        tau_ref, M_ref = model.inverse_dynamics(q, v, a), model.mass_matrix(q)
        dq_ref, dv_ref = (np.array(x) for x in ref.partials(q, v, a, p))
        tau, dq, dv, M = kern.derivatives(p, q, v, a)
        worst["id"] = max(worst["id"], _rel(kern.inverse_dynamics(p, q, v, a), tau_ref))
        worst["id_deriv_pass"] = max(worst["id_deriv_pass"], _rel(tau, tau_ref))
        worst["M"] = max(worst["M"], _rel(kern.mass_matrix(p, q), M_ref))
        worst["M_deriv_pass"] = max(worst["M_deriv_pass"], _rel(M, M_ref))
        worst["dq"] = max(worst["dq"], _rel(dq, dq_ref))
        worst["dv"] = max(worst["dv"], _rel(dv, dv_ref))
        qd = rng.normal(size=model.tree.nq)
        k_ref, kq_ref, kv_ref = (np.array(x) for x in ref.kin(q, v, qd))
        kq, kv = kern.kinematics_jacobian(q, v)
        worst["kin"] = max(worst["kin"], _rel(kern.kinematics(q, v, qd), k_ref.ravel()))
        worst["kin_dq"] = max(worst["kin_dq"], _rel(kq, kq_ref))
        worst["kin_dv"] = max(worst["kin_dv"], _rel(kv, kv_ref))
    return worst


def test_robot3(lib):
    worst = _compare(lib, emdyn.load(SPECS / "robot3.yaml"), seed=1)
    assert all(e < TOL for e in worst.values()), worst


def test_mixed_tree(lib, write_spec):
    model = emdyn.load(write_spec(MIXED_TREE))
    assert model.tree.nq == 9 and model.tree.nv == 8  # free base (7/6), slide, elbow
    worst = _compare(lib, model, seed=2)
    assert all(e < TOL for e in worst.values()), worst


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_random_tree(lib, write_spec, seed):
    model = emdyn.load(write_spec(random_tree_spec(seed)))
    types = {lk.joint.type + ("/locked" if lk.joint.locked else "") for lk in model.tree.links}
    assert "free" in types and len(types) >= 4, types
    worst = _compare(lib, model, seed=seed)
    assert all(e < TOL for e in worst.values()), worst


def test_random_trees_cover_every_joint_kind(write_spec):
    """The seeds above, together, exercise each joint kind, and a free joint below the root."""
    kinds, free_mid = set(), False
    for seed in RANDOM_SEEDS:
        model = emdyn.load(write_spec(random_tree_spec(seed)))
        for lk in model.tree.links:
            kinds.add((lk.joint.type, lk.joint.locked))
            free_mid |= lk.joint.type == "free" and lk.parent >= 0
    assert kinds >= {("revolute", False), ("prismatic", False), ("free", False), ("fixed", False),
                     ("revolute", True), ("prismatic", True)}, kinds
    assert free_mid


def test_markers_poses_and_energy(lib, write_spec):
    """Marker positions against model.forward_kinematics, body energies against the
    model's energy outputs (the mixed tree has no motors or springs, so those are the
    bodies' alone), and KE = v^T M v / 2."""
    n_markers = 0
    for text in (MIXED_TREE, random_tree_spec(12)):
        model = emdyn.load(write_spec(text))
        tables = tables_from_dae(model.dae)
        kern = RbdKernel(lib, tables)
        p = model.parameter_vector()
        rng = np.random.default_rng(5)
        names = list(model.output_names)
        for _ in range(4):
            q, v, _a = random_state(model, rng)
            fk = model.forward_kinematics(q)
            xyz = kern.markers(p, q)
            for k, name in enumerate(tables["marker_names"]):
                np.testing.assert_allclose(xyz[k], fk[name], rtol=0, atol=1e-14)
            x = np.concatenate([q, v])
            y = np.array(model.outputs(0.0, x, np.zeros_like(x), p, np.zeros(0))).ravel()
            ke, pe = kern.energy(p, q, v)
            assert abs(ke - y[names.index("energy.kinetic")]) <= 1e-13 * max(1.0, abs(ke))
            assert abs(pe - y[names.index("energy.potential")]) <= 1e-13 * max(1.0, abs(pe))
            M = kern.mass_matrix(p, q)
            assert abs(ke - 0.5 * v @ M @ v) <= 1e-13 * max(1.0, ke)
            R, pos = kern.poses(p, q)
            np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
                                       atol=1e-14)
        n_markers += tables["n_markers"]
    assert n_markers >= 3


def test_parameters_are_read_from_p(lib):
    """Changing masses, inertias, frame offsets and gravity in p changes the kernel's
    result exactly as it changes the CasADi model's."""
    model = emdyn.load(SPECS / "robot3.yaml")
    kern = RbdKernel(lib, tables_from_dae(model.dae))
    rng = np.random.default_rng(7)
    # every entry moved on its own, into p directly: overrides would refuse the tensors that
    # are no rigid body's, which do not matter to reading p
    p = model.parameter_vector()
    for i, n in enumerate(model.parameters.names):
        if n.startswith(("bodies.", "joints.", "gravity")):
            p[i] = p[i] * rng.uniform(0.5, 1.5) + rng.uniform(-0.1, 0.1)
    q, v, a = random_state(model, rng)
    tau_ref = np.array(model.mechanism.inverse_dynamics(q, v, a, p)).ravel()
    assert _rel(kern.inverse_dynamics(p, q, v, a), tau_ref) < TOL
    assert _rel(kern.inverse_dynamics(model.parameter_vector(), q, v, a), tau_ref) > 1e-3


def test_leading_dimensions_and_zeros(lib, write_spec):
    """Blocks written with ld > nv land in place; padding rows stay untouched, and the
    entries off the tree's branches are exact zeros."""
    model = emdyn.load(write_spec(random_tree_spec(13)))
    tables = tables_from_dae(model.dae)
    kern = RbdKernel(lib, tables)
    nq, nv, ld = model.tree.nq, model.tree.nv, model.tree.nv + 3
    p, (q, v, a) = model.parameter_vector(), random_state(model, np.random.default_rng(3))
    tau, dq_ref, dv_ref, M_ref = kern.derivatives(p, q, v, a)
    bufs = [np.full((ld, n), np.nan, order="F") for n in (nq, nv, nv)]
    ptr = [b.ctypes.data_as(C.POINTER(C.c_double)) for b in bufs]
    d = [np.ascontiguousarray(x, dtype=float) for x in (p, q, v, a)]
    dp = [x.ctypes.data_as(C.POINTER(C.c_double)) for x in d]
    rc = lib.rbd_id_derivatives(kern.ref, *dp, None, ptr[0], ld, ptr[1], ld, ptr[2], ld,
                                kern.work.ctypes.data_as(C.POINTER(C.c_double)))
    assert rc == 0
    for b, ref in zip(bufs, (dq_ref, dv_ref, M_ref)):
        np.testing.assert_array_equal(b[:nv], ref)
        assert np.isnan(b[nv:]).all()
    pat_q, pat_v = derivative_pattern(tables)
    assert not pat_q.all() and np.all(dq_ref[~pat_q] == 0) and np.all(dv_ref[~pat_v] == 0)
    assert np.all(M_ref[~pat_v] == 0)


def test_generated_tables_compile_and_agree(lib, write_spec, tmp_path):
    """to_c's arrays compiled with rbd.c give bit-identical results to the ctypes
    tables, and a name that is not a C identifier is escaped."""
    model = emdyn.load(write_spec(MIXED_TREE))
    tables = tables_from_dae(model.dae)
    src = tmp_path / "tables.c"
    src.write_text('#include "rbd.h"\n' + to_c(tables, "my-model.") +
                   "const rbd_model *get_model(void) { return &my_model_rbd_model; }\n")
    so = tmp_path / "libtables.so"
    cmd = ["cc", *BUILD_FLAGS, f"-I{RUNTIME}", str(src), str(RUNTIME / "rbd.c"), "-lm", "-o", str(so)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    gen = C.CDLL(str(so))
    gen.get_model.restype = C.c_void_p
    mptr = gen.get_model()
    kern = RbdKernel(lib, tables)
    p, (q, v, a) = model.parameter_vector(), random_state(model, np.random.default_rng(9))
    tau, work = np.zeros(model.tree.nv), np.zeros(kern.work.size)
    args = [np.ascontiguousarray(x, dtype=float) for x in (p, q, v, a)] + [tau, work]
    gen.rbd_id.argtypes = [C.c_void_p] + [C.POINTER(C.c_double)] * 6
    gen.rbd_check.argtypes = [C.c_void_p, C.c_int]
    assert gen.rbd_check(mptr, len(p)) == 0
    assert gen.rbd_id(mptr, *[x.ctypes.data_as(C.POINTER(C.c_double)) for x in args]) == 0
    np.testing.assert_array_equal(tau, kern.inverse_dynamics(p, q, v, a))


def test_check_rejects_malformed_tables(lib):
    model = emdyn.load(SPECS / "robot3.yaml")
    tables = dict(tables_from_dae(model.dae))
    tables["parent"] = np.array([-1, 2, 1], dtype=np.int32)  # a child before its parent
    with pytest.raises(ValueError):
        RbdKernel(lib, tables)
    tables = dict(tables_from_dae(model.dae))
    tables["p_index"] = tables["p_index"].copy()
    tables["p_index"][5] = len(model.parameters)  # offset past the end of p
    with pytest.raises(ValueError):
        RbdKernel(lib, tables)


def test_abi_matches_ctypes_mirror(lib):
    from emdyn.runtime.rbd_binding import RbdModel

    lib.rbd_harness_sizeof_model.restype = C.c_size_t
    assert lib.rbd_harness_sizeof_model() == C.sizeof(RbdModel)
