"""Scale benchmark (issue 5, item 7): code size, compile time and simulate time of large models.

Cases:

- ``specs/antenna.yaml`` (floating bus + two flexible panels, 61 DOF, kernel backend) over
  10 s at rtol 1e-6/atol 1e-8 and at rtol 1e-4/atol 1e-6: steps, factorizations, real-time
  factor (10 s / wall time);
- serial chains of n = 10, 30, 100 revolute links written here (:func:`chain_spec`: uniform
  rods of 0.1 m and 0.1 kg along x, axes alternating z/y, a spring-damper on every joint,
  gravity -z, one BE343J behind a current-feedback driver on the first joint), over 1 s, with
  the kernel backend and, where the build finishes within ``BUILD_LIMIT`` seconds, the
  symbolic backend (a size whose linear extrapolation from the previous one exceeds the
  limit is not attempted).

Every (case, backend) runs in its own Python process (``--worker``) so that a build over the
limit can be killed with its gcc. Per case: generated C bytes (``emdyn.codegen.emit.generate``;
kernel backend: also per function), code generation time, cold ``emdyn.compile(model)`` into an
empty cache with the runtime library's and the model library's gcc times separately
(``sim.runtime.compile_seconds``, ``sim.build.compile_seconds``), and simulate wall times
(medians) with the solver counters.

Newton-matrix cost at the largest chain, kernel backend, two ways:

- derived: simulate with ``measure_time=True`` at several (rtol, max_order) settings and fit
  ``model_seconds = c_F * residual_evals + c_J * newton_evals`` by least squares;
- direct: the kernel's ``rbd_id_derivatives`` (what the Newton matrix needs from the mechanism)
  timed by benchmarks/bench_rbd.py's C loop, built with the runtime library's flags, plus the
  CasADi ``newton_rest`` function (the rest of the Newton matrix) compiled with the model's
  flags and timed by the same kind of C loop, both at a state of the simulated trajectory.

Usage
-----
    python benchmarks/bench_scale.py            # full run, writes the bench_scale section
    python benchmarks/bench_scale.py --quick    # smoke run: chains 10, 30; fewer repetitions
    python benchmarks/bench_scale.py --no-write # print the section instead of writing it
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import queue
import resource
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "benchmarks" / "README.md"
SECTION = "bench_scale"
ANTENNA = ROOT / "specs" / "antenna.yaml"

ANTENNA_T_END = 10.0  # [s]
ANTENNA_TOLS = ((1e-6, 1e-8), (1e-4, 1e-6))
CHAIN_T_END = 1.0  # [s]
CHAIN_TOLS = ((1e-6, 1e-8),)
#: Output times per run (the output pass is cheap at this count, the integration dominates).
N_OUTPUT = 101
SIZES_FULL, SIZES_QUICK = (10, 30, 100), (10, 30)
#: A build (code generation + gcc of the model library, runtime excluded) over this is killed.
BUILD_LIMIT = 120.0  # [s]
#: A worker's simulations (after its build) over this are killed.
SIM_LIMIT = 900.0  # [s]
COMPILE_REPS_FULL, COMPILE_REPS_QUICK = 3, 1
SIM_REPS_FULL, SIM_REPS_QUICK = 7, 3
#: (rtol, max_order) settings of the Newton-cost regression: different mixes of residual and
#: Newton evaluations.
#: Newton evaluations are few (Jacobians are reused over many steps), so the fit resolves
#: their cost only roughly; the direct timing below is the firmer figure.
FIT_SETTINGS = ((1e-3, 5), (1e-4, 5), (1e-5, 5), (1e-6, 5), (1e-7, 5), (1e-8, 5), (1e-4, 2), (1e-6, 2), (1e-8, 3))
#: --quick runs the symbolic backend only up to this n (a bigger build takes minutes).
SYMBOLIC_MAX_N_QUICK = 10

#: The issue's targets.
TARGET_ANTENNA_COMPILE = 10.0  # [s]
TARGET_ANTENNA_RTF = 100.0
TARGET_CHAIN_COMPILE = 30.0  # [s] at n = 100
#: "grows no faster than ~n": log-log slope of the model library's compile time over n.
TARGET_COMPILE_SLOPE = 1.2
TARGET_NEWTON = 0.5e-3  # [s] at n = 100


def chain_spec(n: int) -> str:
    """A serial chain of n uniform rods (0.1 m, 0.1 kg) on revolute joints, axes alternating
    z and y, a spring-damper (1 N m/rad, 0.01 N m s/rad) on every joint, gravity along -z,
    a BE343J through a 100:1 gear and a current-feedback driver on the first joint."""
    lines = ["format: emdyn/1", f"name: chain{n}", "gravity: [0, 0, -9.81]", "bodies:"]
    for i in range(n):
        lines += [f"  l{i}:", "    mass: 0.1 kg",
                  "    shape: {type: rod, length: 0.1 m, axis: x, center: [0.05, 0, 0]}"]
    lines.append("joints:")
    for i in range(n):
        lines += [f"  j{i}:", "    type: revolute", f"    parent: {'world' if i == 0 else f'l{i - 1}'}",
                  f"    child: l{i}", f"    axis: {'[0, 0, 1]' if i % 2 == 0 else '[0, 1, 0]'}"]
        if i:
            lines.append("    parent_frame: {position: [0.1, 0, 0]}")
    lines.append("force_elements:")
    for i in range(n):
        lines += [f"  s{i}:", "    type: spring_damper", f"    joint: j{i}", "    stiffness: 1 N*m/rad",
                  "    damping: 0.01 N*m*s/rad"]
    lines += ["motors:", "  m1:", "    catalog: be343j", "    joint: j0", "    gear: 100",
              "    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}", "    input: 5*sin(2*pi*t)"]
    return "\n".join(lines) + "\n"


# -- worker (one case, one backend, own process) ------------------------------------------------
def _emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def _median(xs):
    return statistics.median(xs)


def _children_cpu() -> float:
    """User + system CPU seconds of the finished child processes (gcc) so far."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def worker(args) -> int:
    """Build and run one case; every phase's result goes to stdout as one JSON line."""
    import emdyn
    from emdyn.codegen.build import build_runtime
    from emdyn.codegen.emit import generate

    tmp = Path(args.tmp)
    if args.case == "antenna":
        path, t_end, tols = ANTENNA, ANTENNA_T_END, ANTENNA_TOLS
    else:
        n = int(args.case)
        path, t_end, tols = tmp / f"chain{n}.yaml", CHAIN_T_END, CHAIN_TOLS
        path.write_text(chain_spec(n))
    t0 = time.perf_counter()
    model = emdyn.Model(emdyn.load(path).spec, backend=args.backend)
    _emit({"phase": "loaded", "load_s": time.perf_counter() - t0, "backend": model.backend, "nx": len(model.states),
           "nv": model.tree.nv})
    t0 = time.perf_counter()
    gen = generate(model.dae)
    gen_s = time.perf_counter() - t0
    files = {k: len(v.encode()) for k, v in gen.files.items()}
    _emit({"phase": "generated", "gen_s": gen_s, "files": files})
    if model.backend == "kernel":
        _emit({"phase": "per_function", **per_function_bytes(model)})
    # The runtime library is built first on its own, so that the CPU time of each gcc run
    # (getrusage of the children) can be told apart; compile() then finds it in the cache.
    # CPU seconds barely move with the machine's load, wall seconds do.
    cold, runtime_s, model_s, runtime_cpu, model_cpu, sim = [], [], [], [], [], None
    for k in range(args.compile_reps):
        cache = tmp / f"cache-{args.case}-{args.backend}-{k}"
        cpu0, t0 = _children_cpu(), time.perf_counter()
        rt = build_runtime(cache_dir=cache)
        cpu1 = _children_cpu()
        sim = emdyn.compile(model, cache_dir=cache)
        cpu2, t2 = _children_cpu(), time.perf_counter()
        assert not rt.cache_hit and sim.runtime.cache_hit and not sim.build.cache_hit
        cold.append(t2 - t0)
        runtime_s.append(rt.compile_seconds)
        model_s.append(sim.build.compile_seconds)
        runtime_cpu.append(cpu1 - cpu0)
        model_cpu.append(cpu2 - cpu1)
        _emit({"phase": "compiled" if k == 0 else "recompiled", "rep": k})
    _emit({"phase": "built", "cold_s": cold, "runtime_s": runtime_s, "model_s": model_s, "runtime_cpu": runtime_cpu,
           "model_cpu": model_cpu, "load": os.getloadavg()[0]})
    t_eval = np.linspace(0.0, t_end, N_OUTPUT)
    for rtol, atol in tols:
        res = sim.simulate(t_end, t_eval=t_eval, rtol=rtol, atol=atol)  # warm-up and counters
        walls, c_s = [], []
        for _ in range(args.sim_reps):
            t0 = time.perf_counter()
            r = sim.simulate(t_end, t_eval=t_eval, rtol=rtol, atol=atol)
            r.y  # noqa: B018 -- the named outputs (read lazily) count as part of the run here
            walls.append(time.perf_counter() - t0)
            c_s.append(r.solver.total_seconds)
        measured = sim.simulate(t_end, t_eval=t_eval, rtol=rtol, atol=atol, measure_time=True)
        _emit({"phase": "simulated", "rtol": rtol, "atol": atol, "t_end": t_end, "wall_s": walls, "c_s": c_s,
               "stats": {k: v for k, v in res.solver.stats.items() if isinstance(v, (int, float))},
               "model_s": measured.solver.model_seconds, "total_s": measured.solver.total_seconds,
               "load": os.getloadavg()[0]})
    if args.newton:
        _emit({"phase": "newton", **newton_cost(model, sim, t_end, t_eval, tmp)})
    _emit({"phase": "done"})
    return 0


def per_function_bytes(model) -> dict:
    """Bytes of CasADi C of each generated function alone (the kernel backend's three), and
    the CPU seconds of gcc compiling each alone with the model's flags."""
    import casadi as ca

    from emdyn.codegen.compiler import DEFAULT_FLAGS

    sizes, cpu = {}, {}
    for name, fn in model.dae.functions("bench_", ("residual_rest", "newton_rest", "outputs")).items():
        with tempfile.TemporaryDirectory() as d:
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int"})
            cg.add(fn)
            cg.generate(d + os.sep)
            src = Path(d) / f"{name}.c"
            sizes[name] = src.stat().st_size
            before = _children_cpu()
            subprocess.run(["cc", *DEFAULT_FLAGS, str(src), "-lm", "-o", str(Path(d) / f"lib{name}.so")], check=True)
            cpu[name] = _children_cpu() - before
    return {"bytes": sizes, "gcc_cpu": cpu}


def newton_cost(model, sim, t_end, t_eval, tmp: Path) -> dict:
    """Per-evaluation costs of the residual and the Newton matrix (see the module docstring)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from emdyn.codegen.build import RUNTIME_FLAGS
    from emdyn.codegen.rbd_tables import tables_from_dae
    from emdyn.runtime.rbd_binding import RbdKernel, build_library

    import bench_rbd

    # derived: least squares over runs with different residual/Newton mixes
    rows, secs, runs = [], [], []
    for rtol, order in FIT_SETTINGS:
        r = sim.simulate(t_end, t_eval=t_eval, rtol=rtol, atol=rtol * 1e-2, max_order=order, measure_time=True)
        st = r.solver.stats
        rows.append([st["residual_evals"], st["newton_evals"]])
        secs.append(r.solver.model_seconds)
        runs.append({"rtol": rtol, "max_order": order, "residual_evals": st["residual_evals"],
                     "newton_evals": st["newton_evals"], "model_s": r.solver.model_seconds,
                     "total_s": r.solver.total_seconds, "factorizations": st["factorizations"]})
    # relative least squares (each run weighs alike, whatever its length), with the
    # coefficients' standard errors from the residual
    A, b = np.array(rows, float), np.array(secs)
    Aw, bw = A / b[:, None], np.ones_like(b)
    coef, *_ = np.linalg.lstsq(Aw, bw, rcond=None)
    resid = Aw @ coef - bw
    dof = max(len(b) - 2, 1)
    cov = float(resid @ resid) / dof * np.linalg.inv(Aw.T @ Aw)
    stderr = np.sqrt(np.diag(cov))
    fit_rel_resid = float(np.sqrt(np.mean(resid**2)))
    # direct: kernel (runtime flags) + CasADi newton_rest (model flags) at a mid-run state
    mid = sim.simulate(t_end, t_eval=np.array([0.0, 0.5 * t_end]), rtol=1e-6, atol=1e-8)
    x, xd = mid.x[-1], mid.xd[-1]
    nq, nv = model.tree.nq, model.tree.nv
    p, u = model.parameter_vector(), model.input_values(0.5 * t_end)
    lib = build_library(tmp / "librbd_runtime_flags.so", [bench_rbd.HARNESS], flags=RUNTIME_FLAGS)
    kern = bench_rbd.kernel_times(lib, RbdKernel(lib, tables_from_dae(model.dae)),
                                  (p, x[:nq], x[nq:nq + nv], xd[nq:nq + nv]))
    fns = model.dae.functions("bench_", ("newton_rest", "residual_rest"))
    cj = 1.0 / 1e-3  # a typical 1/h; the cost does not depend on it
    direct = {}
    for name, fn in fns.items():
        built = bench_rbd._bench_c(fn, tmp, name, timeout=BUILD_LIMIT)
        inputs = [np.array([0.5 * t_end]), x, xd, p, u] + ([np.array([cj])] if name == "newton_rest" else [])
        direct[name] = bench_rbd.median_per_call(built["timer"](inputs)) if built["compile_s"] is not None else None
    return {"fit": {"residual_s": float(coef[0]), "newton_s": float(coef[1]), "rel_resid": fit_rel_resid,
                    "residual_se": float(stderr[0]), "newton_se": float(stderr[1])},
            "runs": runs, "kernel_id_s": kern["id"], "kernel_deriv_s": kern["deriv"],
            "newton_rest_s": direct["newton_rest"], "residual_rest_s": direct["residual_rest"],
            "runtime_flags": " ".join(RUNTIME_FLAGS)}


# -- parent ---------------------------------------------------------------------------------------
def run_worker(case: str, backend: str, tmp: Path, compile_reps: int, sim_reps: int, newton: bool, log) -> dict:
    """Run one worker; kill it (and its gcc) when the build exceeds BUILD_LIMIT or the rest
    SIM_LIMIT. Returns the merged records plus ``status`` ('ok', 'build limit', 'failed')."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", case, backend, str(tmp),
           "--compile-reps", str(compile_reps), "--sim-reps", str(sim_reps)] + (["--newton"] if newton else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout] + [lines.put(None)], daemon=True).start()
    err_tail: list = []
    threading.Thread(target=lambda: [err_tail.append(ln) for ln in proc.stderr], daemon=True).start()
    out = {"case": case, "backend_requested": backend, "status": "ok", "phases": []}
    deadline = None
    build_started = None
    while True:
        timeout = None if deadline is None else max(0.0, deadline - time.perf_counter())
        try:
            line = lines.get(timeout=timeout)
        except queue.Empty:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            out["status"] = "build limit" if "built" not in out["phases"] else "simulate limit"
            out["killed_after_s"] = time.perf_counter() - (build_started or 0.0)
            log(f"  {case}/{backend}: killed ({out['status']}) after phases {out['phases']}")
            return out
        if line is None:
            break
        rec = json.loads(line)
        phase = rec.pop("phase")
        out["phases"].append(phase)
        out.setdefault(phase, rec)
        if phase == "simulated":
            out.setdefault("sims", []).append(rec)
        if phase == "loaded":
            build_started = time.perf_counter()
            deadline = build_started + BUILD_LIMIT
        elif phase == "built":
            deadline = time.perf_counter() + SIM_LIMIT
        log(f"  {case}/{backend}: {phase} {json.dumps(rec)[:200]}")
    if proc.wait() != 0 or "done" not in out["phases"]:
        out["status"] = "failed"
        out["error"] = "".join(err_tail[-5:]).strip()[-400:]
        log(f"  {case}/{backend}: failed: {out['error']}")
    return out


def expected_build(prev, n: int):
    """Linear extrapolation of the previous size's build time ``(n_prev, seconds or None)``
    (None: it hit the limit)."""
    if prev is None:
        return None
    n_prev, secs = prev
    return math.inf if secs is None else secs * n / n_prev


def build_seconds(rec: dict):
    """Code generation + first model-library gcc [s], None when the build did not finish."""
    if rec.get("status") != "ok" and "built" not in rec.get("phases", ()):
        return None
    return rec["generated"]["gen_s"] + rec["built"]["model_s"][0]


# -- report ---------------------------------------------------------------------------------------
def _kb(b) -> str:
    return f"{b / 1e3:.0f}" if b >= 1e4 else f"{b / 1e3:.1f}"


def _c_bytes(rec) -> int:
    return sum(v for k, v in rec["generated"]["files"].items() if k.endswith(".c"))


def _slope(n0, t0, n1, t1) -> float:
    return math.log(t1 / t0) / math.log(n1 / n0)


def render(args, meta, recs: list, skipped: dict) -> str:
    from readme_section import markers

    start, end = markers(SECTION)
    L = [start, "## Scale: code size, compile time, simulate time (issue 5)", "",
         "Produced by (do not edit by hand):", "", f"    {args.command}", "",
         f"- date: {datetime.date.today().isoformat()}; machine: {meta['nproc']} CPUs, {meta['cpu']}; `{meta['gcc']}`",
         f"- {meta['emdyn']}; Python {meta['python']}, casadi {meta['casadi']}",
         f"- antenna: `specs/antenna.yaml` over {ANTENNA_T_END:g} s; chains: n uniform rods (0.1 m, 0.1 kg) "
         "on revolute "
         "joints, axes alternating z/y, a spring-damper (1 N m/rad, 0.01 N m s/rad) on every joint, gravity, a BE343J "
         f"(100:1, current-feedback driver, 5 sin(2πt) V) on the first joint, over {CHAIN_T_END:g} s "
         "(`chain_spec` in the script)",
         f"- every (case, backend) in its own process; build limit {BUILD_LIMIT:.0f} s (code generation + model "
         f"library gcc); compile into an empty cache: the runtime library (`build_runtime`), then "
         "`emdyn.compile(model)`; "
         f"{args.compile_reps} repetitions (kernel) / 1 (symbolic); simulate: {N_OUTPUT} output times, "
         f"{args.sim_reps} wall times of `simulate()` plus the first read of its outputs after a warm-up; "
         "real-time factor = simulated time / wall time",
         "- the 2 CPUs were shared with other jobs: 1-minute load average " + ", ".join(
             f"{r['case_label']} ({r['backend_requested']}) {r['built']['load']:.1f}" for r in recs if "built" in r) +
         ". Wall times under load overstate the cost; gcc's CPU seconds (user + system, `getrusage` of the "
         "children) hardly depend on it", "",
         "### Code size and compile time", "",
         "| case | backend | states | generated C [kB] | codegen [s] | model library gcc: wall median / min [s] | "
         "CPU [s] | runtime library gcc: wall / CPU [s] | cold: runtime + `compile()` [s] |",
         "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for rec in recs:
        name, be = rec["case_label"], rec["backend_requested"]
        if rec["status"] != "ok" and "built" not in rec["phases"]:
            gen = rec.get("generated")
            size, gen_s = (_kb(_c_bytes(rec)), f"{gen['gen_s']:.1f}") if gen else ("—", "not finished")
            why = (f"{rec['status']}: not finished after {rec.get('killed_after_s', 0):.0f} s"
                   if rec["status"] != "failed" else f"failed: {rec.get('error', '')[-120:]}")
            nx = rec.get("loaded", {}).get("nx", "—")
            L.append(f"| {name} | {be} | {nx} | {size} | {gen_s} | {why} | — | — | — |")
            continue
        b = rec["built"]
        L.append(f"| {name} | {rec['loaded']['backend']} | {rec['loaded']['nx']} | {_kb(_c_bytes(rec))} | "
                 f"{rec['generated']['gen_s']:.2f} | {_median(b['model_s']):.2f} / {min(b['model_s']):.2f} | "
                 f"{_median(b['model_cpu']):.2f} | {_median(b['runtime_s']):.2f} / {_median(b['runtime_cpu']):.2f} | "
                 f"{_median(b['cold_s']):.2f} |")
    for (name, be), why in skipped.items():
        L.append(f"| {name} | {be} | — | — | — | not attempted: {why} | — | — | — |")
    L += ["", "Generated C: the model's `.c` files (CasADi functions + descriptor).", ""]
    per = [r for r in recs if "per_function" in r]
    if per:
        L += ["With the kernel backend most of the generated C, and most of gcc's time, is the `outputs` function "
              "(named signals, energies, marker positions; evaluated only at output times, not during the "
              "integration). Each function generated and compiled alone (model flags):", "",
              "| case | " + " | ".join(f"{k} [kB / gcc CPU s]" for k in per[0]["per_function"]["bytes"]) + " |",
              "|---|" + "---:|" * len(per[0]["per_function"]["bytes"])]
        for r in per:
            pf = r["per_function"]
            L.append(f"| {r['case_label']} | " + " | ".join(f"{_kb(pf['bytes'][k])} / {pf['gcc_cpu'][k]:.2f}"
                                                          for k in pf["bytes"]) + " |")
        L.append("")
    # simulate
    L += ["### Simulate", "", "| case | backend | rtol / atol | wall median / min [ms] | C integration [ms] | "
          "real-time factor (median / best) | steps | residual evals | Newton evals | factorizations | "
          "model code share |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for rec in recs:
        for s in rec.get("sims", []):
            wall = _median(s["wall_s"])
            st = s["stats"]
            L.append(f"| {rec['case_label']} | {rec['loaded']['backend']} | {s['rtol']:g} / {s['atol']:g} | "
                     f"{wall * 1e3:.1f} / {min(s['wall_s']) * 1e3:.1f} | {_median(s['c_s']) * 1e3:.1f} | "
                     f"{s['t_end'] / wall:.1f}x / {s['t_end'] / min(s['wall_s']):.1f}x | {st['steps']} | "
                     f"{st['residual_evals']} | {st['newton_evals']} | {st['factorizations']} | "
                     f"{s['model_s'] / s['total_s'] * 100:.0f}% |")
    L += ["", "Model code share: `model_seconds / total_seconds` of a separate `measure_time=True` run (time in "
          "generated code and the rigid-body kernel; the rest is bdf.c: dense LU of the Newton matrix, error "
          "norms, prediction).", ""]
    L += render_newton(recs)
    L += render_targets(recs)
    L += ["", end, ""]
    return "\n".join(L)


def render_newton(recs) -> list:
    rec = next((r for r in recs if "newton" in r), None)
    if rec is None:
        return []
    nw = rec["newton"]
    us = lambda s: "—" if s is None else f"{s * 1e6:.1f}"
    direct = None if nw["newton_rest_s"] is None else nw["kernel_deriv_s"] + nw["newton_rest_s"]
    direct_f = None if nw["residual_rest_s"] is None else nw["kernel_id_s"] + nw["residual_rest_s"]
    L = [f"### Newton matrix at {rec['case_label']} (kernel backend, {rec['loaded']['nx']} states)", "",
         "| quantity | residual [µs] | Newton matrix [µs] |", "|---|---:|---:|",
         f"| derived: relative least-squares fit of `model_seconds` over {len(nw['runs'])} runs (rms relative "
         f"residual {nw['fit']['rel_resid']:.1%}; ± one standard error) | {us(nw['fit']['residual_s'])} ± "
         f"{us(nw['fit']['residual_se'])} | {us(nw['fit']['newton_s'])} ± {us(nw['fit']['newton_se'])} |",
         f"| direct: rigid-body kernel (`rbd_id` / `rbd_id_derivatives`, `{nw['runtime_flags']}`) | "
         f"{us(nw['kernel_id_s'])} | {us(nw['kernel_deriv_s'])} |",
         f"| direct: CasADi `residual_rest` / `newton_rest` (model flags) | {us(nw['residual_rest_s'])} | "
         f"{us(nw['newton_rest_s'])} |",
         f"| direct: sum (not timed: zeroing the dense {rec['loaded']['nx']}² matrix and adding the blocks into it) | "
         f"{us(direct_f)} | {us(direct)} |", "",
         "Runs of the fit:", "", "| rtol | max order | residual evals | Newton evals | factorizations | "
         "model_seconds [ms] | total_seconds [ms] | outside model code per factorization [ms] |",
         "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in nw["runs"]:
        L.append(f"| {r['rtol']:g} | {r['max_order']} | {r['residual_evals']} | {r['newton_evals']} | "
                 f"{r['factorizations']} | {r['model_s'] * 1e3:.1f} | {r['total_s'] * 1e3:.1f} | "
                 f"{(r['total_s'] - r['model_s']) / max(r['factorizations'], 1) * 1e3:.2f} |")
    return L + ["", "The last column is an upper bound of one dense LU of the Newton matrix (it also holds the "
                "rest of bdf.c's per-step work).", ""]


def _verdict(wall: float, cpu: float, ok) -> str:
    """Met by both measures, by neither, or by one of them only (the machine was shared)."""
    w, c = ok(wall), ok(cpu)
    if w and c:
        return "yes"
    if not w and not c:
        return "**no**"
    return "by CPU time only (wall time under load: no)" if c else "by wall time only"


def _met(direct: float, fit_hi: float) -> str:
    """Whether the Newton-matrix target holds, by the fit's upper bound and by direct timing."""
    if direct < TARGET_NEWTON and fit_hi < TARGET_NEWTON:
        return "yes"
    return "yes (direct timing)" if direct < TARGET_NEWTON else "**no**"


def render_targets(recs) -> list:
    L = ["### Targets of the issue", "", "Compile targets are judged on the model's own build (code generation + "
         "model library gcc; the runtime library is built once per emdyn version), by the wall-time median and by "
         "gcc's CPU time.", "", "| target | measured | met |", "|---|---|---|"]
    ant = next((r for r in recs if r["case"] == "antenna" and "built" in r), None)
    if ant:
        b, gen = ant["built"], ant["generated"]["gen_s"]
        wall, cpu = gen + _median(b["model_s"]), gen + _median(b["model_cpu"])
        L.append(f"| antenna compiles in < {TARGET_ANTENNA_COMPILE:g} s | {wall:.1f} s wall, {cpu:.1f} s CPU (cold "
                 f"with the runtime library: {_median(b['cold_s']):.1f} s wall) | "
                 f"{_verdict(wall, cpu, lambda x: x < TARGET_ANTENNA_COMPILE)} |")
        rtf = {s["rtol"]: (s["t_end"] / _median(s["wall_s"]), s["t_end"] / min(s["wall_s"])) for s in ant.get("sims",
                                                                                                              [])}
        best = min(v[1] for v in rtf.values()) if rtf else 0.0
        L.append(f"| antenna: 10 s ≥ {TARGET_ANTENNA_RTF:g}x faster than real time | " +
                 ", ".join(f"{m:.0f}x (best {bst:.0f}x) at rtol {k:g}" for k, (m, bst) in rtf.items()) + " | " +
                 ("yes" if rtf and min(v[0] for v in rtf.values()) >= TARGET_ANTENNA_RTF else
                  ("in the best runs only" if best >= TARGET_ANTENNA_RTF else "**no**")) + " |")
    kern = sorted((int(r["case"]), r["generated"]["gen_s"] + _median(r["built"]["model_s"]),
                    r["generated"]["gen_s"] + _median(r["built"]["model_cpu"])) for r in recs
                   if r["case"] != "antenna" and r["backend_requested"] == "kernel" and "built" in r)
    if len(kern) >= 2:
        def slopes(k):
            return [_slope(a[0], a[k], b[0], b[k]) for a, b in zip(kern, kern[1:])]
        overall = lambda k: _slope(kern[0][0], kern[0][k], kern[-1][0], kern[-1][k])
        text = "; ".join(f"{what}: " + ", ".join(f"{row[k]:.2f} s" for row in kern) + " (slopes " +
                         ", ".join(f"{x:.2f}" for x in slopes(k)) + f", overall {overall(k):.2f})"
                         for what, k in (("wall", 1), ("CPU", 2)))
        L.append(f"| compile time grows no faster than ~n (every log-log slope ≤ {TARGET_COMPILE_SLOPE:g}), "
                 f"n = {', '.join(str(r[0]) for r in kern)} | {text} | "
                 f"{_verdict(max(slopes(1)), max(slopes(2)), lambda x: x <= TARGET_COMPILE_SLOPE)} |")
        big = next((r for r in kern if r[0] == 100), None)
        if big is not None:
            L.append(f"| compile < {TARGET_CHAIN_COMPILE:g} s at n = 100 | {big[1]:.1f} s wall, {big[2]:.1f} s CPU | "
                     f"{_verdict(big[1], big[2], lambda x: x < TARGET_CHAIN_COMPILE)} |")
    nwr = next((r for r in recs if "newton" in r), None)
    if nwr and nwr["case"] == "100":
        nw = nwr["newton"]
        direct = nw["kernel_deriv_s"] + (nw["newton_rest_s"] or 0.0)
        fit_hi = nw["fit"]["newton_s"] + 2 * nw["fit"]["newton_se"]
        L.append(f"| Newton matrix at n = 100 < {TARGET_NEWTON * 1e3:g} ms | {direct * 1e3:.3f} ms direct (kernel + "
                 f"CasADi rest); derived from the counters {nw['fit']['newton_s'] * 1e3:.3f} ± "
                 f"{nw['fit']['newton_se'] * 1e3:.3f} ms | "
                 f"{_met(direct, fit_hi)} |")
    return L


def meta() -> dict:
    import casadi as ca
    from bench_simulate import machine

    m = machine()
    m["casadi"] = ca.__version__
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: chains 10 and 30, fewer repetitions")
    ap.add_argument("--no-write", action="store_true", help="print the README section instead of writing it")
    ap.add_argument("--worker", nargs=3, metavar=("CASE", "BACKEND", "TMP"), help=argparse.SUPPRESS)
    ap.add_argument("--compile-reps", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--sim-reps", type=int, default=3, help=argparse.SUPPRESS)
    ap.add_argument("--newton", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        args.case, args.backend, args.tmp = args.worker
        return worker(args)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from readme_section import write_section

    env = f"PYTHONPATH={shlex.quote(os.environ['PYTHONPATH'])} " if os.environ.get("PYTHONPATH") else ""
    args.command = env + "python benchmarks/bench_scale.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv))
    sizes = SIZES_QUICK if args.quick else SIZES_FULL
    args.compile_reps = COMPILE_REPS_QUICK if args.quick else COMPILE_REPS_FULL
    args.sim_reps = SIM_REPS_QUICK if args.quick else SIM_REPS_FULL

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    recs, skipped = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as d:
        tmp = Path(d)
        log("antenna ...")
        rec = run_worker("antenna", "auto", tmp, args.compile_reps, args.sim_reps, False, log)
        rec["case_label"] = "antenna"
        recs.append(rec)
        skipped[("antenna", "symbolic")] = ("the expanded symbolic Newton matrix of the 61-DOF antenna is 28 MB of C "
                                            "that gcc did not finish in 10 minutes "
                                            "(emdyn/model/passes.py, KERNEL_MIN_DOF)")
        prev_symbolic = None
        for n in sizes:
            for backend in ("kernel", "symbolic"):
                label = f"chain n = {n}"
                guess = expected_build(prev_symbolic, n) if backend == "symbolic" else None
                if backend == "symbolic" and args.quick and n > SYMBOLIC_MAX_N_QUICK:
                    skipped[(label, backend)] = f"--quick runs the symbolic backend up to n = {SYMBOLIC_MAX_N_QUICK}"
                    continue
                if guess is not None and guess > BUILD_LIMIT:
                    skipped[(label, backend)] = (
                        f"n = {prev_symbolic[0]} " + ("exceeded the limit" if prev_symbolic[1] is None else
                                                      f"took {prev_symbolic[1]:.0f} s") +
                        f", so linear growth alone gives > {BUILD_LIMIT:.0f} s")
                    continue
                log(f"chain {n} {backend} ...")
                reps = args.compile_reps if backend == "kernel" else 1
                rec = run_worker(str(n), backend, tmp, reps, args.sim_reps,
                                 backend == "kernel" and n == max(sizes), log)
                rec["case_label"] = label
                recs.append(rec)
                if backend == "symbolic":
                    prev_symbolic = (n, build_seconds(rec))
    section = render(args, meta(), recs, skipped)
    if not args.no_write:
        write_section(README, SECTION, section)
        log(f"wrote {README.relative_to(ROOT)}")
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
