"""Measure compile time and per-call runtime of CasADi-generated C per flag set.

The result decides ``emdyn.codegen.compiler.DEFAULT_FLAGS``. The test function
stands in for what emdyn compiles: the recursive Newton-Euler inverse dynamics of
a spatial serial chain (alternating joint axes, offsets, full inertias, gravity)
together with its Jacobian with respect to ``(q, qd, qdd)``, which is the
residual-plus-Newton-matrix pair a BDF step evaluates. CasADi emits it as one
long branch-free straight-line function, which is the shape that makes high
optimisation levels slow to compile.

Runtime is measured inside C: a driver exported from the same shared library
(compiled with the same flags) calls the model ``--calls`` times and times the
loop with ``clock_gettime``, so neither ctypes nor Python overhead enters the
per-call figure. Each flag set is compiled and timed ``--reps`` times; the
table reports medians.

Usage
-----
    python benchmarks/bench_compile_flags.py [--links 3 6 10] [--reps 3]
        [--calls 100000] [--cc cc] [--out benchmarks/compile_flags.md]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

#: Flags every variant shares: what a loadable shared library needs.
BASE_FLAGS = ("-std=c99", "-fPIC", "-shared")

#: Optimisation variants compared. ``-march=native`` is measured to know what
#: is being left on the table, not because it is a candidate default: it makes
#: a cached library non-portable across machines sharing a cache folder (and
#: the cache key would not notice, since it holds the flags, not the CPU).
#: ``-ftime-report`` on the 10-link model shows where compile time goes for
#: this code shape: register allocation (IRA + LRA, run at every level from
#: -O1 up) and tree PRE (-O2/-Os only) dominate. PRE is the one expensive pass
#: that can be dropped on its own, hence the ``-fno-tree-pre`` rows.
#: ``-fno-semantic-interposition`` lets gcc inline CasADi's global helper functions
#: (casadi_sq, ...), which -fPIC otherwise calls through the PLT.
VARIANTS = (
    ("-O0",),
    ("-O1",),
    ("-Os",),
    ("-Os", "-fno-semantic-interposition"),
    ("-Os", "-fno-tree-pre"),
    ("-O2",),
    ("-O2", "-fno-tree-pre"),
    ("-O3",),
    ("-Os", "-march=native"),
    ("-O2", "-march=native"),
)

#: Name of the CasADi function inside the generated C.
FUNCTION_NAME = "invdyn_jac"

#: Driver exported by the benchmark library. It perturbs the input on every
#: call (so no call can be treated as a repeat) and accumulates an output into
#: a volatile sink (so the call cannot be discarded).
DRIVER_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include "model.h"

static casadi_real g_in[3][64];
static casadi_real g_out[2][4096];
static casadi_int g_iw[4096];
static casadi_real g_w[65536];

double bench_seconds_per_call(long n_calls) {
    const casadi_real* arg[8];
    casadi_real* res[8];
    casadi_int n_in = NAME_n_in(), n_out = NAME_n_out();
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    struct timespec t0, t1;
    volatile casadi_real sink = 0;
    long k;
    int i;
    NAME_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > 4096 || sz_w > 65536) return -1.0;
    for (i = 0; i < n_in; ++i) arg[i] = g_in[i];
    for (i = 0; i < n_out; ++i) res[i] = g_out[i];
    for (i = 0; i < 64; ++i) {
        g_in[0][i] = 0.1 * i; g_in[1][i] = 0.2 - 0.01 * i; g_in[2][i] = 0.3;
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n_calls; ++k) {
        g_in[0][0] += 1e-9;
        NAME(arg, res, g_iw, g_w, 0);
        sink += g_out[0][0];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    return ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)) / n_calls;
}
""".replace("NAME", FUNCTION_NAME)


def _rot(axis: int, angle):
    """Rotation matrix (child to parent) about coordinate axis 0, 1 or 2."""
    c, s = ca.cos(angle), ca.sin(angle)
    if axis == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def build_function(n_links: int) -> ca.Function:
    """Inverse dynamics of an ``n_links`` spatial chain and its Jacobian.

    Parameters
    ----------
    n_links : int
        Number of revolute joints; axes cycle z, y, x.

    Returns
    -------
    casadi.Function
        ``(q, qd, qdd) -> (tau, d tau / d(q, qd, qdd))``.
    """
    q = ca.SX.sym("q", n_links)
    qd = ca.SX.sym("qd", n_links)
    qdd = ca.SX.sym("qdd", n_links)
    axes = [(2, 1, 0)[i % 3] for i in range(n_links)]
    unit = [ca.DM.eye(3)[:, a] for a in axes]
    offset = [ca.DM([0.05 * (i + 1), 0.02, 0.3]) for i in range(n_links)]
    com = [ca.DM([0.1, 0.01 * i, 0.15]) for i in range(n_links)]
    mass = [2.0 - 0.1 * i for i in range(n_links)]
    inertia = [ca.DM([[0.02, 0.001, 0.0], [0.001, 0.03, 0.002], [0.0, 0.002, 0.01 + 0.001 * i]])
               for i in range(n_links)]

    rots = [_rot(axes[i], q[i]) for i in range(n_links)]
    w = ca.SX.zeros(3)
    wd = ca.SX.zeros(3)
    acc = ca.SX(ca.DM([0.0, 0.0, 9.81]))  # base acceleration standing in for gravity
    forces, torques = [], []
    for i in range(n_links):
        rt = rots[i].T
        w_par = rt @ w
        wd_new = rt @ wd + unit[i] * qdd[i] + ca.cross(w_par, unit[i] * qd[i])
        acc = rt @ (acc + ca.cross(wd, offset[i]) + ca.cross(w, ca.cross(w, offset[i])))
        w = w_par + unit[i] * qd[i]
        wd = wd_new
        acc_com = acc + ca.cross(wd, com[i]) + ca.cross(w, ca.cross(w, com[i]))
        forces.append(mass[i] * acc_com)
        torques.append(inertia[i] @ wd + ca.cross(w, inertia[i] @ w))

    tau = [None] * n_links
    f_next = ca.SX.zeros(3)
    n_next = ca.SX.zeros(3)
    for i in reversed(range(n_links)):
        if i + 1 < n_links:
            f_child = rots[i + 1] @ f_next
            n_child = rots[i + 1] @ n_next + ca.cross(offset[i + 1], f_child)
        else:
            f_child = ca.SX.zeros(3)
            n_child = ca.SX.zeros(3)
        f_i = f_child + forces[i]
        n_i = torques[i] + n_child + ca.cross(com[i], forces[i])
        tau[i] = ca.dot(unit[i], n_i)
        f_next, n_next = f_i, n_i
    tau = ca.vertcat(*tau)
    x = ca.vertcat(q, qd, qdd)
    return ca.Function(FUNCTION_NAME, [q, qd, qdd], [tau, ca.jacobian(tau, x)],
                       ["q", "qd", "qdd"], ["tau", "jac"])


def generate_sources(fn: ca.Function, folder: Path) -> list[Path]:
    """Write ``model.c``/``model.h`` (CasADi) and ``driver.c`` into ``folder``."""
    gen = ca.CodeGenerator("model.c", {"with_header": True})
    gen.add(fn)
    # generate() takes a path prefix; passing the folder avoids changing the cwd.
    gen.generate(str(folder) + os.sep)
    (folder / "driver.c").write_text(DRIVER_C)
    return [folder / "model.c", folder / "driver.c"]


def compile_once(cc: str, opt: tuple[str, ...], sources: list[Path], out: Path) -> float:
    """Compile ``sources`` into ``out`` with ``opt`` flags; return wall seconds."""
    cmd = [cc, *BASE_FLAGS, *opt, "-o", str(out), *map(str, sources), "-lm"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"compile failed: {shlex.join(cmd)}\n{proc.stderr}")
    return elapsed


def run_once(lib_path: Path, n_calls: int) -> float:
    """Load ``lib_path`` and return the driver's measured seconds per call."""
    lib = ctypes.CDLL(str(lib_path))
    lib.bench_seconds_per_call.restype = ctypes.c_double
    lib.bench_seconds_per_call.argtypes = [ctypes.c_long]
    lib.bench_seconds_per_call(max(n_calls // 10, 1))  # warm caches and branch predictors
    value = lib.bench_seconds_per_call(n_calls)
    if value < 0:
        raise RuntimeError("driver work buffers too small for this model")
    return value


def measure(cc: str, n_links: int, reps: int, n_calls: int) -> tuple[list[dict], dict]:
    """Run every variant ``reps`` times and return rows of medians plus context.

    Repetitions are the outer loop, so a burst of load from other processes on
    the machine hits every variant alike instead of skewing one of them.
    """
    fn = build_function(n_links)
    compile_s = {opt: [] for opt in VARIANTS}
    call_s = {opt: [] for opt in VARIANTS}
    size = {}
    with tempfile.TemporaryDirectory(prefix="emdyn-bench-") as tmp:
        folder = Path(tmp)
        sources = generate_sources(fn, folder)
        context = {
            "model_c_lines": len((folder / "model.c").read_text().splitlines()),
            "n_instructions": fn.n_instructions(),
        }
        for rep in range(reps):
            for idx, opt in enumerate(VARIANTS):
                # A fresh file name per build: dlopen of a path already loaded
                # returns the old library instead of the new one.
                lib = folder / f"libbench_{idx}_{rep}.so"
                compile_s[opt].append(compile_once(cc, opt, sources, lib))
                call_s[opt].append(run_once(lib, n_calls))
                size[opt] = lib.stat().st_size
                print(f"  {n_links} links rep {rep} {' '.join(opt):20s} "
                      f"compile {compile_s[opt][-1]:6.2f} s  call {1e6 * call_s[opt][-1]:8.3f} us",
                      file=sys.stderr, flush=True)
    rows = [{
        "flags": " ".join(opt),
        "compile_s": statistics.median(compile_s[opt]),
        "call_us": 1e6 * statistics.median(call_s[opt]),
        "call_spread": max(call_s[opt]) / min(call_s[opt]) - 1.0,
        "so_kib": size[opt] / 1024,
    } for opt in VARIANTS]
    return rows, context


def format_table(rows: list[dict]) -> str:
    """Markdown table; runtime also relative to -O2 so trade-offs read directly."""
    ref = next(r for r in rows if r["flags"] == "-O2")
    lines = [
        "| flags | compile [s] | per call [us] | call spread | call vs -O2 "
        "| compile vs -O2 | .so [KiB] |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['flags']}` | {r['compile_s']:.2f} | {r['call_us']:.3f} | "
            f"{100 * r['call_spread']:.0f}% | "
            f"{r['call_us'] / ref['call_us']:.2f}x | {r['compile_s'] / ref['compile_s']:.2f}x | "
            f"{r['so_kib']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--links", type=int, nargs="+", default=[3, 6, 10],
                        help="chain sizes (joints) to measure")
    parser.add_argument("--reps", type=int, default=3, help="repetitions per variant (>=3)")
    parser.add_argument("--calls", type=int, default=100_000, help="calls timed per run")
    parser.add_argument("--cc", default=os.environ.get("CC", "cc"), help="C compiler")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write")
    args = parser.parse_args(argv)
    if args.reps < 3:
        parser.error("--reps must be at least 3 for a meaningful median")

    proc = subprocess.run([args.cc, "--version"], check=False, capture_output=True, text=True)
    if proc.returncode != 0:
        parser.error(f"{args.cc} --version failed: {proc.stderr.strip()}")
    version = proc.stdout.splitlines()[0]
    sections = []
    for n_links in args.links:
        rows, context = measure(args.cc, n_links, args.reps, args.calls)
        title = (f"## {n_links}-link chain: {context['n_instructions']} SX instructions, "
                 f"{context['model_c_lines']} lines of C")
        sections.append(title + "\n\n" + format_table(rows))
        print(sections[-1] + "\n", flush=True)
    if args.out is not None:
        command = "python " + shlex.join(["benchmarks/bench_compile_flags.py",
                                          *(sys.argv[1:] if argv is None else argv)])
        header = (
            "# Compile flags for CasADi-generated model code\n\n"
            f"Produced by:\n\n    {command}\n\n"
            f"- compiler: `{version}` ({platform.machine()}, {os.cpu_count()} CPUs)\n"
            f"- casadi {ca.__version__}; model: RNEA inverse dynamics of an n-link spatial "
            "chain plus its Jacobian w.r.t. (q, qd, qdd), one CasADi SX function\n"
            f"- base flags for every row: `{' '.join(BASE_FLAGS)}` and `-lm`\n"
            f"- medians over {args.reps} builds; per call = loop of {args.calls} calls timed "
            "in C with clock_gettime (driver in the same .so, same flags); call spread = "
            "max/min - 1 over the builds, a noise indicator\n\n"
        )
        args.out.write_text(header + "\n\n".join(sections) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
