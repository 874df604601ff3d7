"""Benchmark: a sampled PID controller in the loop of robot3 (emdyn.closed_loop, the C plant).

The README's PID law on robot3's three joints (the same gains, target and integral
update), sampled at 1 and 10 kHz for 1 s, run four ways in one process:

- ``emdyn closed_loop``: the controller in Python, each sample one C run of emdyn's BDF;
- ``emdyn_advance (C)``: the controller in C, each sample one ``emdyn_advance`` call
  (``advance_driver.c``, built here with the generated robot3 C), the shape of embedded or
  hardware-in-the-loop code; it also measures the slowest sample, the real-time margin;
- ``CVODES (jit C)`` and ``IDAS (jit C)``: CasADi's integrators on the same model (the
  explicit ODE, and the DAE with ``suppress_algebraic``, as in bench_simulate.py), one
  call per sample from Python with the same controller.

Accuracy: the joint angles at every sample against emdyn's closed loop at rtol 1e-10;
each peer runs at the loosest rtol of RTOLS that reaches emdyn's error at rtol 1e-6.
Times are medians of REPS rounds, methods interleaved in each round; the machine is
shared, so read the ratios. Writes the ``bench_closed_loop`` section of
``benchmarks/README.md``.

    python benchmarks/bench_closed_loop.py            # full run, writes the section
    python benchmarks/bench_closed_loop.py --no-write # print the section instead
"""

from __future__ import annotations

import argparse
import datetime
import gc
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import emdyn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_simulate import machine  # noqa: E402

from peers import PEER_JIT_FLAGS, CasadiForms, Problem, Segment  # noqa: E402
from readme_section import markers, write_section  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "robot3.yaml"
README = ROOT / "benchmarks" / "README.md"
SECTION = "bench_closed_loop"

T_END = 1.0  # [s]
PERIODS = (1e-3, 1e-4)  # [s]: 1 and 10 kHz
RTOL, RTOL_REF = 1e-6, 1e-10
ATOL_PER_RTOL = 1e-2
#: Tolerances tried for the peers, loosest first (CVODES is more accurate than emdyn at the
#: same rtol here, see the notes).
RTOLS = (1e-4, 3.16e-5, 1e-5, 3.16e-6, 1e-6, 3.16e-7, 1e-7, 3.16e-8)
REPS = 5
#: The README's PID law: gains [V/rad, V/(rad s), V s/rad] and target [rad].
KP, KI, KD = 100.0, 200.0, 10.0
TARGET = np.array([0.3, -0.2, 0.1])


class Pid:
    """The controller of every method (the C driver has the same lines): the integral
    takes the error at the sample before the command is formed."""

    def __init__(self, period: float):
        self.period = period
        self.integral = np.zeros(3)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        error = TARGET - x[0:3]
        self.integral = self.integral + self.period * error
        return KP * error + KI * self.integral - KD * x[3:6]


def run_emdyn(sim, period: float, rtol: float) -> tuple[np.ndarray, dict]:
    pid = Pid(period)
    res = sim.closed_loop(lambda t, s: pid(s.x), period, T_END, rtol=rtol, atol=rtol * ATOL_PER_RTOL)
    return res.x[:, 0:3], res.solver.stats


class SundialsLoop:
    """A CasADi integrator over one sample [0, T], called once per sample with the held
    inputs and the sample's start time as parameters."""

    def __init__(self, model, forms: CasadiForms, plugin: str, period: float, rtol: float):
        self.model, self.forms, self.plugin, self.period = model, forms, plugin, period
        opts = {"reltol": rtol, "abstol": rtol * ATOL_PER_RTOL, "max_num_steps": 10**6, "jit": True,
                "compiler": "shell", "jit_options": {"compiler": "gcc", "flags": list(PEER_JIT_FLAGS)}}
        f = forms
        if plugin == "idas":
            dae = {"t": f.t, "x": f.x, "z": f.z, "p": f.pu, "ode": f.z, "alg": f.residual}
            opts["suppress_algebraic"] = True
        else:
            dae = {"t": f.t, "x": f.x, "p": f.pu, "ode": f.ode}
        started = time.perf_counter()
        self.integrator = ca.integrator(f"{plugin}_sample", plugin, dae, 0.0, [period], opts)
        self.build_seconds = time.perf_counter() - started
        self.p = model.parameter_vector()

    def run(self) -> tuple[np.ndarray, dict]:
        n = int(np.ceil(T_END / self.period - 1e-9))
        pid, x, rows, steps = Pid(self.period), self.model.default_x0(), [], 0
        z0 = np.zeros(len(x))
        rows.append(x[0:3])
        for k in range(n):
            u = pid(x)
            args = {"x0": x, "p": np.concatenate([self.p, u, [k * self.period]])}
            if self.plugin == "idas":
                args["z0"] = z0
            x = np.array(self.integrator(**args)["xf"]).ravel()
            steps += self.integrator.stats()["nsteps"]
            rows.append(x[0:3])
        return np.array(rows), {"steps": steps}


def build_driver(directory: Path) -> Path:
    runtime = ROOT / "emdyn" / "runtime"
    exe = directory / "advance_driver"
    cmd = ["cc", "-O2", "-std=c99", f"-I{runtime}",
           *sorted(str(p) for p in (ROOT / "generated" / "robot3").glob("*.c")),
           *sorted(str(p) for p in runtime.glob("*.c")),
           str(Path(__file__).resolve().parent / "advance_driver.c"), "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True)
    return exe


def run_driver(exe: Path, period: float, rtol: float) -> dict:
    out = subprocess.run([str(exe), repr(period), repr(T_END), repr(rtol), repr(rtol * ATOL_PER_RTOL)],
                         check=True, capture_output=True, text=True).stdout.split()
    n, steps, total = int(out[0]), int(out[1]), float(out[2])
    return {"samples": n, "steps": steps, "seconds": total, "median_us": float(out[3]), "p99_us": float(out[4]),
            "max_us": float(out[5]), "q_end": np.array([float(v) for v in out[6:9]])}


def timed(fn) -> tuple[float, object]:
    gc.collect()
    gc.disable()
    try:
        started = time.perf_counter()
        out = fn()
        return time.perf_counter() - started, out
    finally:
        gc.enable()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print the README section instead of writing it")
    parser.add_argument("--reps", type=int, default=REPS)
    args = parser.parse_args(argv)
    model = emdyn.load(SPEC)
    sim = emdyn.compile(model)
    p, x0 = model.parameter_vector(), model.default_x0()
    problem = Problem(p, x0, np.array([0.0, T_END]), (Segment(0.0, T_END, np.zeros(3), np.array([1])),))
    forms = CasadiForms(model, problem)
    rows, notes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_driver(Path(tmp))
        for period in PERIODS:
            ref, _ = run_emdyn(sim, period, RTOL_REF)
            err = lambda q, ref=ref: float(np.max(np.abs(q - ref)))
            q_emdyn, st_emdyn = run_emdyn(sim, period, RTOL)
            target_err = err(q_emdyn)
            peers = {}
            for plugin in ("cvodes", "idas"):
                for rtol in RTOLS:
                    loop = SundialsLoop(model, forms, plugin, period, rtol)
                    q, st = loop.run()
                    if err(q) <= target_err or rtol == RTOLS[-1]:
                        peers[plugin] = (loop, rtol, err(q), st)
                        break
            drv = run_driver(exe, period, RTOL)
            drv_err = float(np.max(np.abs(drv["q_end"] - ref[-1])))
            times = {"emdyn": [], "cvodes": [], "idas": [], "driver": []}
            for _ in range(args.reps):
                times["emdyn"].append(timed(lambda period=period: run_emdyn(sim, period, RTOL))[0])
                for plugin, (loop, *_rest) in peers.items():
                    times[plugin].append(timed(loop.run)[0])
                times["driver"].append(run_driver(exe, period, RTOL)["seconds"])
            med = {k: statistics.median(v) for k, v in times.items()}
            n = len(ref) - 1
            base = med["emdyn"]
            rows.append((period, "emdyn closed_loop (Python controller)", RTOL, target_err, st_emdyn["steps"], n,
                         med["emdyn"], base))
            rows.append((period, "emdyn_advance (C controller)", RTOL, drv_err, drv["steps"], n, med["driver"], base))
            for plugin, name in (("cvodes", "CVODES (jit C)"), ("idas", "IDAS (jit C)")):
                loop, rtol, e, st = peers[plugin]
                rows.append((period, name + " per sample", rtol, e, st["steps"], n, med[plugin], base))
            notes.append(f"at {1 / period:.0f} Hz, emdyn_advance per sample: median {drv['median_us']:.1f} µs, 99th "
                         f"percentile {drv['p99_us']:.1f} µs, slowest {drv['max_us']:.1f} µs (a shared machine: "
                         f"preemption shows here), against a period of {period * 1e6:.0f} µs")
    start, end = markers(SECTION)
    m = machine()
    out = [start, "## A sampled controller in the loop: robot3 under the README's PID law", "",
           "Produced by (do not edit by hand):", "", "    python benchmarks/bench_closed_loop.py", "",
           f"- date: {datetime.date.today()}; machine: {m['nproc']} CPUs, {m['cpu']}; `{m['gcc']}`",
           f"- {m['emdyn']}", f"- Python {m['python']}, casadi {m['casadi']}, numpy {m['numpy']}",
           f"- task: `specs/robot3.yaml`, {T_END:g} s, PID on the three joints (kp {KP:g} V/rad, ki {KI:g} V/(rad s), "
           f"kd {KD:g} V s/rad, target {TARGET.tolist()} rad), inputs held over each sample; atol = "
           f"{ATOL_PER_RTOL:g}·rtol; medians of {args.reps} interleaved rounds",
           f"- error: max |q - q_ref| [rad] over the joint angles at every sample (emdyn_advance: at t_end only; it "
           f"takes the same steps as emdyn's closed loop), "
           f"q_ref = emdyn's closed loop at rtol {RTOL_REF:g}; peers at the loosest rtol of {list(RTOLS)} that "
           f"reaches emdyn's error", "",
           "| rate | method | rtol | error [rad] | steps | samples | wall [s] | per sample [µs] | real time / wall "
           "| / emdyn |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for period, name, rtol, e, steps, n, wall, base in rows:
        out.append(f"| {1 / period:.0f} Hz | {name} | {rtol:.3g} | {e:.2e} | {steps} | {n} | {wall:.3f} | "
                   f"{1e6 * wall / n:.1f} | {T_END / wall:.1f}x | {wall / base:.2f}x |")
    out += ["", *[f"- {note}" for note in notes], "", end]
    section = "\n".join(out) + "\n"
    if args.no_write:
        print(section)
    else:
        write_section(README, SECTION, section)
        print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
