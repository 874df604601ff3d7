"""Backend choice (issue 20, item 4): cold compile and simulate time, symbolic vs kernel.

For every shipped spec that both backends can build (loop-free trees) and for robots of
example-robot-data imported with a motor overlay written here (a BE343J through 100:1 behind a
current-feedback driver on every revolute joint, small sine voltages): a cold
``emdyn.compile(model)`` into an empty cache (code generation + the model library's gcc; the
runtime library is built once per process beforehand and not counted), then 2 s of simulation
at rtol 1e-6 (median of REPS). Each (robot, backend) runs in its own process with a build limit
of BUILD_LIMIT seconds (the process group, gcc included, is killed past it).

The table says, per robot, which backend ``auto`` picks and how far it is from the fastest
backend in compile and in run time: the targets are <= 2x the fastest compile and <= 1.1x
the fastest run.

Usage
-----
    python benchmarks/bench_backends.py            # full run, writes the bench_backends section
    python benchmarks/bench_backends.py --quick    # three robots, fewer repetitions
    python benchmarks/bench_backends.py --no-write # print the section instead of writing it
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "benchmarks" / "README.md"
SHIPPED = ("pendulum", "motor_inertia", "robot3", "robot3_nogravity", "ur5", "panda", "solo12", "antenna")
IMPORTED = {  # name: (path under example-robot-data's robots/, floating base)
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", False),
    "finger_edu": ("finger_edu_description/robots/finger_edu.urdf", False),
    "hextilt_arm5": ("hextilt_description/urdf/hextilt_flying_arm_5.urdf", False),
    "so100": ("so_arm_description/urdf/so100.urdf", False),
    "kinova": ("kinova_description/robots/kinova.urdf", False),
    "z1": ("z1_description/urdf/z1.urdf", False),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", False),
    "anymal_c": ("anymal_c_simple_description/urdf/anymal.urdf", True),
    "talos": ("talos_data/robots/talos_reduced.urdf", True),
}
QUICK = ("robot3", "ur5", "kinova")
BUILD_LIMIT = 300.0  # [s]
#: Above this many DOF the symbolic backend is not attempted: its Newton matrix grows with
#: n^2..n^3 terms (a 30-link chain's compiles for minutes: the "Scale" section).
SYMBOLIC_MAX_DOF = 20
T_END, RTOL, REPS = 2.0, 1e-6, 7


def robots_folder() -> Path:
    dist = importlib.metadata.distribution("example-robot-data")
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def overlay_spec(name: str, urdf: Path, floating: bool, folder: Path) -> Path:
    """A spec for ``urdf`` with a BE343J on every revolute joint that has a coordinate."""
    from emdyn.spec.urdf import read_urdf

    robot = read_urdf(urdf, floating=floating)
    driven = [j for j, e in robot.joints.items() if e["type"] == "revolute" and "mimic" not in e]
    lines = [f"format: emdyn/1\nname: {name}\ngravity: [0, 0, -9.81]\n"
             f"mechanism: {{urdf: {urdf}, floating: {str(floating).lower()}, nonphysical_inertia: warn}}\n"
             "motors:"]
    for k, j in enumerate(driven):
        driver = "{type: current_feedback, gain: 100, sense_resistance: 10 ohm}"
        signal = f"{{type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: {0.7 * k:.2f}}}"
        motor = f"catalog: be343j, joint: {json.dumps(j)}, gear: 100, driver: {driver}, input: {signal}"
        lines.append(f"  m{k}: {{{motor}}}")
    path = folder / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def worker(spec: str, backend: str, reps: int) -> dict:
    import emdyn
    from emdyn.codegen.build import build_runtime

    with tempfile.TemporaryDirectory() as cache:
        build_runtime(cache_dir=cache)  # not counted: built once per emdyn version
        t0 = time.perf_counter()
        model = emdyn.load(spec, backend=backend)
        t1 = time.perf_counter()
        sim = emdyn.compile(model, cache_dir=cache)
        t2 = time.perf_counter()
        sim.simulate(T_END, rtol=RTOL)
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            res = sim.simulate(T_END, rtol=RTOL)
            times.append(time.perf_counter() - t)
        return {"nv": model.tree.nv, "load": t1 - t0, "compile": t2 - t1, "gcc": sim.build.compile_seconds,
                "run": statistics.median(times), "steps": res.solver.stats.get("steps"),
                "auto": emdyn.load(spec).backend}


def run_one(spec: Path, backend: str, reps: int) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(spec), backend, str(reps)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=BUILD_LIMIT + 10 * reps)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"error": f"over {BUILD_LIMIT:.0f} s"}
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    if proc.returncode != 0:
        return {"error": (err.strip().splitlines() or ["failed"])[-1][:120]}
    return json.loads(out.strip().splitlines()[-1])


def render(rows, args) -> str:
    from bench_simulate import machine

    import emdyn

    out = ["<!-- bench_backends:start -->", "## Backend choice: symbolic vs kernel (issue 20, item 4)", "",
           f"`python benchmarks/bench_backends.py{' --quick' if args.quick else ''}`, "
           f"{datetime.date.today().isoformat()}, emdyn {emdyn.__version__}, {machine()['cpu']} "
           f"({os.cpu_count()} CPUs). "
           f"Cold compile: code generation + model-library gcc into an empty cache; run: {T_END:g} s at rtol "
           f"{RTOL:g}, median of {args.reps}. Each in its own process, build limit {BUILD_LIMIT:.0f} s.", "",
           "| robot | DOF | compile symbolic [s] | compile kernel [s] | run symbolic [ms] | run kernel [ms] | auto "
           "| auto's compile / fastest | auto's run / fastest |",
           "|---|---:|---:|---:|---:|---:|---|---:|---:|"]
    for name, res in rows:
        s, k = res.get("symbolic", {}), res.get("kernel", {})
        auto = (s.get("auto") or k.get("auto") or "-")
        cells = []
        for r in (s, k):
            cells.append(f"{r['compile']:.2f}" if "compile" in r else r.get("error", "-"))
        for r in (s, k):
            cells.append(f"{r['run'] * 1e3:.2f}" if "run" in r else "-")
        chosen = res.get(auto, {})
        comp = [r["compile"] for r in (s, k) if "compile" in r]
        run = [r["run"] for r in (s, k) if "run" in r]
        c_ratio = f"{chosen['compile'] / min(comp):.2f}" if "compile" in chosen else "-"
        r_ratio = f"{chosen['run'] / min(run):.2f}" if "run" in chosen else "-"
        nv = s.get("nv", k.get("nv", "-"))
        out.append(f"| {name} | {nv} | {cells[0]} | {cells[1]} | {cells[2]} | {cells[3]} | {auto} | {c_ratio} | "
                   f"{r_ratio} |")
    out += ["", "<!-- bench_backends:end -->"]
    return "\n".join(out) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--only", nargs="+", metavar="ROBOT", help="measure only these robots (implies --no-write)")
    ap.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], args.worker[1], int(args.worker[2]))))
        return 0
    args.reps = 3 if args.quick else REPS
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        specs = [(n, ROOT / "specs" / f"{n}.yaml") for n in SHIPPED]
        robots = robots_folder()
        specs += [(n, overlay_spec(n, robots / rel, fl, Path(folder))) for n, (rel, fl) in IMPORTED.items()]
        for name, spec in specs:
            if (args.quick and name not in QUICK) or (args.only and name not in args.only):
                continue
            res = {"kernel": run_one(spec, "kernel", args.reps)}
            nv = res["kernel"].get("nv", 0)
            res["symbolic"] = run_one(spec, "symbolic", args.reps) if nv <= SYMBOLIC_MAX_DOF else \
                {"error": f"not attempted (> {SYMBOLIC_MAX_DOF} DOF)", "auto": res["kernel"].get("auto")}
            print(name, json.dumps(res), flush=True)
            rows.append((name, res))
    text = render(rows, args)
    if args.no_write or args.only:
        print(text)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from readme_section import write_section

        write_section(README, "bench_backends", text)
        print(f"wrote the bench_backends section of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
