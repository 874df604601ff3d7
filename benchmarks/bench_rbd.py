"""Rigid-body kernel benchmark (issue 5, item 7): emdyn/runtime/rbd.c against CasADi and Pinocchio.

For serial chains of n = 10, 30, 100 revolute links (axes cycling z, y, x; rotated joint
frames; off-centre, non-diagonal inertias; gravity) it measures, per evaluation:

- the C kernel: ``rbd_id`` (RNEA), ``rbd_mass_matrix`` (CRBA) and ``rbd_id_derivatives``
  (tau, M, dID/dq, dID/dv in one call), timed by a C loop (tests/c/rbd_harness.c), built
  with emdyn's default flags (``-Os``) and with ``-O2``; and the cost of building a model
  library from its tables (``to_c`` + rbd.c compiled with emdyn's flags);
- CasADi SX, fully expanded: ``(q, v, a, p) -> (dID/dq, dID/dv, M)`` by ``ca.jacobian`` of
  emdyn's own ``model.mechanism.inverse_dynamics``, generated C compiled with emdyn's flags and timed by a C
  loop; sizes whose compile exceeds ``SX_COMPILE_TIMEOUT`` are reported as skipped (and
  larger ones are not attempted);
- CasADi MX of per-link SX functions (one forward and one backward step function, called
  once per link), the same outputs by MX automatic differentiation, generated C timed the
  same way;
- Pinocchio's ``computeRNEADerivatives`` (and ``rnea``, ``crba``) through its Python API,
  minus the Python call overhead measured on an empty model with the same call.

Every peer's result is checked against the kernel's before it is timed. Medians of
``BLOCKS`` timed blocks of at least ``BLOCK_SECONDS`` each.

Usage
-----
    python benchmarks/bench_rbd.py             # writes the bench_rbd section of README.md
    python benchmarks/bench_rbd.py --no-write  # print it instead
    python benchmarks/bench_rbd.py --sizes 10 30
"""

from __future__ import annotations

import argparse
import ctypes as C
import datetime
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

import emdyn
from emdyn.codegen.compiler import DEFAULT_FLAGS
from emdyn.codegen.rbd_tables import tables_from_dae, to_c
from emdyn.mechanics import spatial as sp
from emdyn.runtime.rbd_binding import RUNTIME, RbdKernel, build_library

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "benchmarks" / "README.md"
HARNESS = ROOT / "tests" / "c" / "rbd_harness.c"
SECTION_START, SECTION_END = "<!-- bench_rbd:start -->", "<!-- bench_rbd:end -->"
sys.path.insert(0, str(ROOT / "tests"))
from pinocchio_ref import build as pinocchio_model  # noqa: E402

SIZES = (10, 30, 100)
#: A CasADi SX build whose gcc run takes longer is abandoned (and bigger sizes skipped).
SX_COMPILE_TIMEOUT = 120.0  # [s]
#: The MX graph's gcc run is abandoned after this long.
MX_COMPILE_TIMEOUT = 300.0  # [s]
BLOCKS = 7
BLOCK_SECONDS = 0.05
#: Harness function ids (tests/c/rbd_harness.c).
H_ID, H_MASS, H_DERIV = 0, 1, 2
#: Agreement required of every peer with the kernel before it is timed (relative).
AGREE = 1e-9
O2_FLAGS = ("-std=c99", "-fPIC", "-shared", "-O2")


def chain_spec(n: int) -> str:
    """A serial chain of n revolute links with rotated frames and off-centre inertias."""
    lines = ["format: emdyn/1", f"name: chain{n}", "gravity: [0, 0, -9.81]", "bodies:"]
    for i in range(n):
        lines += [f"  l{i}:", "    mass: 1.0", "    com: [0.05, 0.01, -0.005]",
                  "    inertia: {xx: 0.001, yy: 0.004, zz: 0.0045, xy: 0.0002, xz: -0.0001, yz: 0.00005}"]
    lines.append("joints:")
    axes = ("[0, 0, 1]", "[0, 1, 0]", "[1, 0, 0]")
    for i in range(n):
        lines += [f"  j{i}:", "    type: revolute", f"    parent: {'world' if i == 0 else f'l{i - 1}'}",
                  f"    child: l{i}", f"    axis: {axes[i % 3]}",
                  f"    parent_frame: {{position: [{0.0 if i == 0 else 0.1}, 0, 0], rpy: [0.1, 0, 0.05]}}"]
    return "\n".join(lines) + "\n"


def median_per_call(run, reps_hint: int = 1) -> float:
    """Median seconds per call of ``run(reps) -> seconds`` over BLOCKS blocks."""
    reps = max(1, reps_hint)
    while run(reps) < BLOCK_SECONDS / 4:
        reps *= 4
    reps = max(1, int(reps * BLOCK_SECONDS / max(run(reps), 1e-9)))
    return statistics.median(run(reps) / reps for _ in range(BLOCKS))


def _dp(a):
    return a.ctypes.data_as(C.POINTER(C.c_double))


def _rel(x, ref) -> float:
    return float(np.abs(np.asarray(x) - ref).max() / max(1.0, np.abs(ref).max()))


# -- the kernel ---------------------------------------------------------------------------
def kernel_times(lib, kern, state) -> dict:
    p, q, v, a = state
    nq, nv = max(kern.nq, 1), max(kern.nv, 1)
    out = np.zeros(nv + nv * nq + 2 * nv * nv + nq * nq + nq * nv)
    chk = C.c_double()
    lib.rbd_harness_time.restype = C.c_double
    lib.rbd_harness_time.argtypes = [C.POINTER(type(kern.model)), *[C.POINTER(C.c_double)] * 4, C.c_int, C.c_long,
                                     C.POINTER(C.c_double), C.POINTER(C.c_double), C.POINTER(C.c_double)]
    keep = [np.ascontiguousarray(x, dtype=float) for x in (p, q, v, a)]
    res = {}
    for key, which in (("id", H_ID), ("mass", H_MASS), ("deriv", H_DERIV)):
        res[key] = median_per_call(lambda reps, w=which: lib.rbd_harness_time(
            kern.ref, *map(_dp, keep), w, reps, _dp(kern.work), _dp(out), C.byref(chk)))
    return res


def library_build(tables, tmp: Path, n: int) -> dict:
    """Generated tables + rbd.c compiled with emdyn's default flags: what a model costs."""
    t0 = time.perf_counter()
    text = '#include "rbd.h"\n' + to_c(tables, f"chain{n}_") + \
        f"const rbd_model *chain_model(void) {{ return &chain{n}_rbd_model; }}\n"
    gen_s = time.perf_counter() - t0
    src = tmp / f"tables{n}.c"
    src.write_text(text)
    t0 = time.perf_counter()
    subprocess.run(["cc", *DEFAULT_FLAGS, f"-I{RUNTIME}", str(src), str(RUNTIME / "rbd.c"), "-lm", "-o",
                    str(tmp / f"libtables{n}.so")], check=True)
    return {"gen_s": gen_s, "bytes": len(text.encode()), "compile_s": time.perf_counter() - t0}


# -- CasADi peers -------------------------------------------------------------------------
def _bench_c(fn: ca.Function, tmp: Path, tag: str, timeout: float) -> dict:
    """Generate C for fn, compile it with a timing loop (emdyn's flags), load it.

    Returns sizes, times and a callable ``time(reps)``; ``compile_s`` None on timeout.
    """
    name = fn.name()
    t0 = time.perf_counter()
    cg = ca.CodeGenerator(f"{tag}.c", {"with_header": False, "casadi_int": "long long int"})
    cg.add(fn)
    cg.generate(str(tmp) + os.sep)
    gen_s = time.perf_counter() - t0
    driver = tmp / f"{tag}_drv.c"
    driver.write_text(f"""#define _POSIX_C_SOURCE 199309L
#include <time.h>
int {name}(const double **arg, double **res, long long int *iw, double *w, int mem);
double bench(const double **arg, double **res, long long int *iw, double *w, long reps) {{
    struct timespec a, b; long k;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < reps; k++) {name}(arg, res, iw, w, 0);
    clock_gettime(CLOCK_MONOTONIC, &b);
    return (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec);
}}
int call(const double **arg, double **res, long long int *iw, double *w) {{ return {name}(arg, res, iw, w, 0); }}
""")
    so = tmp / f"lib{tag}.so"
    t0 = time.perf_counter()
    # own process group, so that a timeout also ends gcc's cc1 child
    proc = subprocess.Popen(["cc", *DEFAULT_FLAGS, str(tmp / f"{tag}.c"), str(driver), "-lm", "-o", str(so)],
                            start_new_session=True)
    try:
        if proc.wait(timeout=timeout) != 0:
            raise RuntimeError(f"compiling {tag}.c failed")
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return {"gen_s": gen_s, "bytes": (tmp / f"{tag}.c").stat().st_size, "compile_s": None}
    compile_s = time.perf_counter() - t0
    lib = C.CDLL(str(so))
    lib.bench.restype = C.c_double
    n_in, n_out = fn.n_in(), fn.n_out()
    iw = np.zeros(max(fn.sz_iw(), 1), dtype=np.int64)
    w = np.zeros(max(fn.sz_w(), 1))
    outs = [np.zeros(max(fn.sparsity_out(k).nnz(), 1)) for k in range(n_out)]
    arg_t, res_t = C.POINTER(C.c_double) * max(fn.sz_arg(), n_in), C.POINTER(C.c_double) * max(fn.sz_res(), n_out)

    def prepare(inputs):
        ins = [np.ascontiguousarray(x, dtype=float) for x in inputs]
        arg, res = arg_t(*map(_dp, ins)), res_t(*map(_dp, outs))
        return ins, arg, res

    def evaluate(inputs):
        ins, arg, res = prepare(inputs)
        lib.call(arg, res, iw.ctypes.data_as(C.POINTER(C.c_longlong)), _dp(w))
        return [np.array(ca.DM(fn.sparsity_out(k), outs[k][:fn.sparsity_out(k).nnz()])) for k in range(n_out)]

    def timer(inputs):
        ins, arg, res = prepare(inputs)
        return lambda reps: lib.bench(arg, res, iw.ctypes.data_as(C.POINTER(C.c_longlong)), _dp(w), C.c_long(reps))

    return {"gen_s": gen_s, "bytes": (tmp / f"{tag}.c").stat().st_size, "compile_s": compile_s,
            "evaluate": evaluate, "timer": timer}


def sx_function(model) -> tuple:
    nq, nv, np_ = model.tree.nq, model.tree.nv, len(model.parameters)
    q, v, a, p = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("a", nv), ca.SX.sym("p", np_)
    t0 = time.perf_counter()
    tau = model.mechanism.inverse_dynamics(q, v, a, p)
    fn = ca.Function("sx_jac", [q, v, a, p], [ca.jacobian(tau, q), ca.jacobian(tau, v), ca.jacobian(tau, a)])
    return fn, time.perf_counter() - t0


def _link_step_functions():
    """Forward and backward Newton-Euler steps of one revolute link as SX Functions
    (the body-frame sweep of emdyn.mechanics.dynamics, one link)."""
    par, pl, cst = ca.SX.sym("par", 12), ca.SX.sym("pl", 16), ca.SX.sym("cst", 21)
    qi, vi, ai = ca.SX.sym("qi"), ca.SX.sym("vi"), ca.SX.sym("ai")
    axis, Rpj, Rcj = cst[0:3], ca.reshape(cst[3:12], 3, 3).T, ca.reshape(cst[12:21], 3, 3).T
    K = sp.skew(axis)
    Rm = ca.SX.eye(3) + ca.sin(qi) * K + (1 - ca.cos(qi)) * (K @ K)
    mass, com, po, co = pl[0], pl[1:4], pl[10:13], pl[13:16]
    ent = pl[4:10]
    inertia = ca.vertcat(ca.horzcat(ent[0], ent[3], ent[4]), ca.horzcat(ent[3], ent[1], ent[5]),
                         ca.horzcat(ent[4], ent[5], ent[2]))
    Rpc = Rpj @ Rm @ Rcj.T
    r = po + Rpj @ (-(Rm @ (Rcj.T @ co)))
    E = Rpc.T
    a_c = Rcj @ axis
    s_w, s_v = a_c, sp.cross(co, a_c)
    wj, vj, awj, avj = s_w * vi, s_v * vi, s_w * ai, s_v * ai
    w_in, v_in = sp.motion_to_child(E, r, par[0:3], par[3:6])
    w, vel = w_in + wj, v_in + vj
    aw_in, av_in = sp.motion_to_child(E, r, par[6:9], par[9:12])
    cw, cv = sp.cross_motion(w, vel, wj, vj)
    aw, av = aw_in + awj + cw, av_in + avj + cv
    hn, hf = sp.inertia_times(mass, com, inertia, w, vel)
    in_, if_ = sp.inertia_times(mass, com, inertia, aw, av)
    cn, cf = sp.cross_force(w, vel, hn, hf)
    fwd = ca.Function("link_fwd", [par, qi, vi, ai, pl, cst],
                      [ca.vertcat(w, vel, aw, av), ca.vertcat(in_ + cn, if_ + cf),
                       ca.vertcat(ca.reshape(E, 9, 1), r), ca.vertcat(s_w, s_v)])
    f, frame, s = ca.SX.sym("f", 6), ca.SX.sym("frame", 12), ca.SX.sym("s", 6)
    E2, r2 = ca.reshape(frame[0:9], 3, 3), frame[9:12]
    pn, pf = sp.force_to_parent(E2, r2, f[0:3], f[3:6])
    bwd = ca.Function("link_bwd", [f, frame, s], [ca.dot(s[0:3], f[0:3]) + ca.dot(s[3:6], f[3:6]),
                                                 ca.vertcat(pn, pf)])
    return fwd, bwd


def mx_function(model, tables) -> tuple:
    """(q, v, a, p) -> (dID/dq, dID/dv, M) as an MX graph of per-link SX step functions."""
    t0 = time.perf_counter()
    fwd, bwd = _link_step_functions()
    nq, nv, np_ = model.tree.nq, model.tree.nv, len(model.parameters)
    q, v, a, p = ca.MX.sym("q", nq), ca.MX.sym("v", nv), ca.MX.sym("a", nv), ca.MX.sym("p", np_)
    grav = ca.vertcat(*[p[int(k)] for k in tables["p_gravity"]])
    states, forces, frames, cols = [], [], [], []
    for i, lk in enumerate(model.tree.links):
        assert lk.joint.type == "revolute" and lk.nq == 1, "the MX peer handles revolute chains only"
        pi = tables["p_index"][16 * i:16 * (i + 1)]
        pl = ca.vertcat(*[p[int(k)] for k in pi])
        cst = ca.DM(np.concatenate([tables["axis"][3 * i:3 * i + 3], tables["R_pj"][9 * i:9 * i + 9],
                                    tables["R_cj"][9 * i:9 * i + 9]]))
        par = states[lk.parent] if lk.parent >= 0 else ca.vertcat(ca.MX.zeros(9, 1), -grav)
        st, f, fr, s = fwd(par, q[lk.q_index], v[lk.v_index], a[lk.v_index], pl, cst)
        states.append(st)
        forces.append(f)
        frames.append(fr)
        cols.append(s)
    tau = [None] * nv
    for i in reversed(range(len(model.tree.links))):
        lk = model.tree.links[i]
        t, fp = bwd(forces[i], frames[i], cols[i])
        tau[lk.v_index] = t
        if lk.parent >= 0:
            forces[lk.parent] = forces[lk.parent] + fp
    tau = ca.vertcat(*tau)
    fn = ca.Function("mx_jac", [q, v, a, p], [ca.jacobian(tau, q), ca.jacobian(tau, v), ca.jacobian(tau, a)])
    return fn, time.perf_counter() - t0


# -- Pinocchio ----------------------------------------------------------------------------
def pinocchio_times(model, state, ref) -> dict:
    pm = pinocchio_model(model)
    data = pm.createData()
    _, q, v, a = state
    # chain: Pinocchio's coordinates are emdyn's (revolute joints only)
    dq, dv, da = pin.computeRNEADerivatives(pm, data, q, v, a)
    agree = max(_rel(dq, ref[1]), _rel(dv, ref[2]), _rel(np.triu(da) + np.triu(da, 1).T, ref[3]))
    empty = pin.Model()
    edata, z = empty.createData(), np.zeros(0)

    def loop(f, *args):
        def run(reps):
            t0 = time.perf_counter()
            for _ in range(reps):
                f(*args)
            return time.perf_counter() - t0
        return run

    overhead = median_per_call(loop(pin.computeRNEADerivatives, empty, edata, z, z, z), 1000)
    out = {"agree": agree, "overhead": overhead}
    out["deriv"] = median_per_call(loop(pin.computeRNEADerivatives, pm, data, q, v, a), 100) - overhead
    out["id"] = median_per_call(loop(pin.rnea, pm, data, q, v, a), 100) - \
        median_per_call(loop(pin.rnea, empty, edata, z, z, z), 1000)
    out["mass"] = median_per_call(loop(pin.crba, pm, data, q), 100) - \
        median_per_call(loop(pin.crba, empty, edata, z), 1000)
    return out


# -- run ------------------------------------------------------------------------------------
def expected_compile(prev, n: int):
    """A lower estimate of a peer's compile time at size n from the previous size
    (``(n_prev, compile_s or None)``): linear growth; None when nothing is known."""
    if prev is None:
        return None
    n_prev, secs = prev
    return float("inf") if secs is None else secs * n / n_prev


def run_size(n: int, tmp: Path, libs: dict, skip: dict, log) -> dict:
    spec = tmp / f"chain{n}.yaml"
    spec.write_text(chain_spec(n))
    t0 = time.perf_counter()
    model = emdyn.load(spec)
    log(f"n={n}: emdyn model {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    tables = tables_from_dae(model.dae)
    row = {"n": n, "nq": model.tree.nq, "nv": model.tree.nv, "tables_s": time.perf_counter() - t0}
    rng = np.random.default_rng(n)
    state = (model.parameter_vector(), rng.uniform(-np.pi, np.pi, model.tree.nq), rng.normal(size=model.tree.nv),
             rng.normal(size=model.tree.nv))
    kern = {k: RbdKernel(lib, tables) for k, lib in libs.items()}
    ref = kern["Os"].derivatives(*state)
    # the kernel against the CasADi model it replaces, at this state
    row["kernel_vs_casadi_id"] = _rel(ref[0], model.inverse_dynamics(*state[1:]))
    for k, lib in libs.items():
        row[f"kernel_{k}"] = kernel_times(lib, kern[k], state)
    row["build"] = library_build(tables, tmp, n)
    log(f"n={n}: kernel {row['kernel_Os']}")
    # MX per-link graph
    if skip.get("mx"):
        row["mx"] = {"skipped": skip["mx"]}
    else:
        row["mx"] = mx_peer(model, tables, tmp, n, ref, state)
        log(f"n={n}: MX {row['mx']}")
    # SX fully expanded
    if skip.get("sx"):
        row["sx"] = {"skipped": skip["sx"]}
    else:
        row["sx"] = sx_peer(model, tmp, n, ref, state)
        log(f"n={n}: SX {row['sx']}")
    # Pinocchio
    row["pin"] = pinocchio_times(model, state, ref)
    assert row["pin"]["agree"] < AGREE, row["pin"]["agree"]
    log(f"n={n}: Pinocchio {row['pin']}")
    return row


def mx_peer(model, tables, tmp, n, ref, state) -> dict:
    fn, build_s = mx_function(model, tables)
    mx = _bench_c(fn, tmp, f"mx{n}", timeout=MX_COMPILE_TIMEOUT)
    mx.update(build_s=build_s, n_instructions=fn.n_instructions())
    if mx["compile_s"] is not None:
        outs = mx["evaluate"](state[1:][:3] + (state[0],))
        mx["agree"] = max(_rel(o, r) for o, r in zip(outs, ref[1:]))
        assert mx["agree"] < AGREE, mx["agree"]
        mx["eval"] = median_per_call(mx["timer"](state[1:][:3] + (state[0],)))
    return {k: x for k, x in mx.items() if not callable(x)}


def sx_peer(model, tmp, n, ref, state) -> dict:
    fn, build_s = sx_function(model)
    sx = _bench_c(fn, tmp, f"sx{n}", timeout=SX_COMPILE_TIMEOUT)
    sx.update(build_s=build_s, n_instructions=fn.n_instructions())
    if sx["compile_s"] is not None:
        outs = sx["evaluate"](state[1:][:3] + (state[0],))
        sx["agree"] = max(_rel(o, r) for o, r in zip(outs, ref[1:]))
        assert sx["agree"] < AGREE, sx["agree"]
        sx["eval"] = median_per_call(sx["timer"](state[1:][:3] + (state[0],)))
    return {k: x for k, x in sx.items() if not callable(x)}


def _us(s) -> str:
    if s is None:
        return "—"
    us = s * 1e6
    return f"{us:.2f}" if us < 10 else (f"{us:.1f}" if us < 1000 else f"{us:.0f}")


def _ratio(x, base) -> str:
    return "—" if x is None or base is None else f"{x / base:.1f}x"


def render(rows, meta) -> str:
    L = [SECTION_START, "## Rigid-body kernel: ID, M and exact derivatives in C (issue 5, item 7)", "",
         "Produced by (do not edit by hand):", "", "    python benchmarks/bench_rbd.py", "",
         f"- date: {meta['date']}; machine: {meta['nproc']} CPUs, {meta['cpu']}; `{meta['gcc']}`",
         f"- {meta['emdyn']}; Python {meta['python']}, casadi {meta['casadi']}, pinocchio {meta['pinocchio']}",
         "- task: serial chains of n revolute links (axes cycling z, y, x; every joint frame rotated; "
         "off-centre, non-diagonal inertias; gravity); one seeded random (q, v, a)",
         "- kernel: `emdyn/runtime/rbd.c` from tables (`emdyn/codegen/rbd_tables.py`), timed by a C loop "
         "(`tests/c/rbd_harness.c`); \"derivatives\" is one `rbd_id_derivatives` call giving tau, M, "
         "dID/dq and dID/dv — what the Newton matrix `dF/dx + cj dF/dx'` needs from the mechanism",
         "- peers compute (dID/dq, dID/dv, M): CasADi SX (`ca.jacobian` of emdyn's `model.mechanism.inverse_dynamics`, "
         "expanded) and CasADi MX (per-link SX step functions called in an MX graph, MX AD), generated "
         f"C compiled with emdyn's flags `{' '.join(DEFAULT_FLAGS)}` and timed by a C loop; Pinocchio "
         "`computeRNEADerivatives` (tau derivatives and M) through Python, minus the call overhead on an "
         "empty model; each peer agrees with the kernel to < 1e-9 relative (checked before timing)",
         f"- medians of {BLOCKS} blocks of ≥ {BLOCK_SECONDS * 1e3:.0f} ms; 2 shared CPUs, so read ratios", ""]
    L += ["### Kernel: per evaluation [µs]", "",
          "| n | ID (-Os) | M (-Os) | derivatives (-Os) | ID (-O2) | M (-O2) | derivatives (-O2) | "
          "model library: C bytes | compile [s] |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        a, b = r["kernel_Os"], r["kernel_O2"]
        L.append(f"| {r['n']} | {_us(a['id'])} | {_us(a['mass'])} | {_us(a['deriv'])} | {_us(b['id'])} | "
                 f"{_us(b['mass'])} | {_us(b['deriv'])} | {r['build']['bytes']} | {r['build']['compile_s']:.2f} |")
    L += ["", "Model library: `to_c` tables + rbd.c compiled together with emdyn's flags (the kernel would "
          "normally live in the runtime library, compiled once; the per-model part is then only the tables).",
          "", "### Derivatives (dID/dq, dID/dv, M) against the peers", "",
          "| n | method | build [s] | instructions | C [kB] | compile [s] | eval [µs] | eval / kernel |",
          "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        base = r["kernel_Os"]["deriv"]
        L.append(f"| {r['n']} | emdyn kernel (-Os) | {r['tables_s']:.3f} (tables) | — | "
                 f"{r['build']['bytes'] / 1e3:.1f} (tables + rbd.c) | {r['build']['compile_s']:.2f} | "
                 f"{_us(base)} | 1.0x |")
        for key, label, limit in (("sx", "CasADi SX expanded", SX_COMPILE_TIMEOUT),
                                  ("mx", "CasADi MX per-link", MX_COMPILE_TIMEOUT)):
            x = r[key]
            if "skipped" in x:
                L.append(f"| {r['n']} | {label} | — | — | — | {x['skipped']} | — | — |")
                continue
            comp = f"{x['compile_s']:.1f}" if x["compile_s"] is not None else f"> {limit:.0f} (abandoned)"
            L.append(f"| {r['n']} | {label} | {x['build_s'] + x['gen_s']:.1f} | {x['n_instructions']} | "
                     f"{x['bytes'] / 1e3:.0f} | {comp} | {_us(x.get('eval'))} | {_ratio(x.get('eval'), base)} |")
        pn = r["pin"]
        L.append(f"| {r['n']} | Pinocchio computeRNEADerivatives | — | — | — | — | {_us(pn['deriv'])} | "
                 f"{_ratio(pn['deriv'], base)} |")
    L += ["", "Pinocchio through Python, overhead subtracted: "
          + "; ".join(f"n = {r['n']}: rnea {_us(r['pin']['id'])} µs (kernel {_us(r['kernel_Os']['id'])}), "
                      f"crba {_us(r['pin']['mass'])} µs (kernel {_us(r['kernel_Os']['mass'])}), call overhead "
                      f"{_us(r['pin']['overhead'])} µs" for r in rows) + ".",
          "", "Forward-mode alternative (dual-number RNEA, one pass per column of dID/dq and dID/dv) not "
          "implemented: a tangent pass costs at least one RNEA, so it needs ≥ (nq + nv)·t_ID = "
          + "; ".join(f"{_us((r['nq'] + r['nv']) * r['kernel_O2']['id'])} µs at n = {r['n']} "
                      f"({(r['nq'] + r['nv']) * r['kernel_O2']['id'] / r['kernel_O2']['deriv']:.0f}x the "
                      f"analytic pass, -O2)"
                      for r in rows) + ", so the analytic recursion is kept.",
          "", "Kernel ID against emdyn's CasADi `model.inverse_dynamics` at the timed state: "
          + ", ".join(f"{r['kernel_vs_casadi_id']:.1e} (n = {r['n']})" for r in rows)
          + " relative; largest relative difference of each peer's derivatives from the kernel's: "
          + "; ".join(f"n = {r['n']}: " + ", ".join(f"{label} {r[k]['agree']:.0e}" for k, label in
                                                    (("sx", "SX"), ("mx", "MX"), ("pin", "Pinocchio"))
                                                    if "agree" in r[k]) for r in rows) + ".",
          "", "Pinocchio's dID/dq is with respect to its tangent space (here equal to emdyn's angles); the "
          "kernel's is with respect to the stored coordinates (7 per free joint, quaternion included).", "",
          SECTION_END, ""]
    return "\n".join(L)


def write_section(path: Path, section: str) -> None:
    """Replace the bench_rbd section of ``path`` (re-read now), or append it."""
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    start, end = text.find(SECTION_START), text.find(SECTION_END)
    if start >= 0 and end > start:
        text = text[:start] + section.rstrip("\n") + text[end + len(SECTION_END):]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


def meta() -> dict:
    cpu = "unknown"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break

    def first(cmd):
        try:
            return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()[0]
        except (OSError, subprocess.CalledProcessError, IndexError):
            return "unknown"

    commit = first(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"])
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "emdyn/runtime/rbd.c",
                            "emdyn/runtime/rbd.h", "emdyn/runtime/arena.h", "emdyn/codegen/rbd_tables.py"],
                           capture_output=True, text=True).stdout.strip()
    return {"date": datetime.date.today().isoformat(), "nproc": os.cpu_count(), "cpu": cpu,
            "gcc": first(["gcc", "--version"]), "python": platform.python_version(), "casadi": ca.__version__,
            "pinocchio": pin.__version__,
            "emdyn": f"emdyn {commit}{' (kernel with uncommitted changes)' if dirty else ''}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_rbd_") as d:
        tmp = Path(d)
        libs = {"Os": build_library(tmp / "librbd_os.so", [HARNESS], flags=DEFAULT_FLAGS),
                "O2": build_library(tmp / "librbd_o2.so", [HARNESS], flags=O2_FLAGS)}
        prev: dict = {}
        for n in sorted(args.sizes):
            skip = {}
            for peer, limit in (("sx", SX_COMPILE_TIMEOUT), ("mx", MX_COMPILE_TIMEOUT)):
                guess = expected_compile(prev.get(peer), n)
                if guess is not None and guess > limit:
                    skip[peer] = (f"not attempted: n = {prev[peer][0]} " +
                                  (f"exceeded {limit:.0f} s" if prev[peer][1] is None else
                                   f"took {prev[peer][1]:.0f} s, so linear growth alone gives > {limit:.0f} s"))
            row = run_size(n, tmp, libs, skip, log)
            for peer in ("sx", "mx"):
                if "skipped" not in row[peer]:
                    prev[peer] = (n, row[peer]["compile_s"])
            rows.append(row)
    section = render(rows, meta())
    if args.no_write:
        print(section)
    else:
        write_section(README, section)
        log(f"wrote {README}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
