"""Real robots from URDF (issue 20, item 8): import, cold compile, cache hit and a 2 s motor run,
against CasADi's IDAS on the same residual at equal accuracy, in one run.

Robots: the shipped UR5, Panda and Solo12 specs (specs/*.yaml, URDFs in specs/urdf/) and
Kinova, ANYmal C (floating) and Talos (reduced, floating) from example-robot-data with the motor
overlay of benchmarks/bench_backends.py (a BE343J through 100:1 behind a current-feedback
driver on every revolute joint, small sine voltages). Per robot:

- import: ``emdyn.load`` of the spec (URDF parsed, merged, model built) [s];
- cold compile: ``emdyn.compile`` into an empty cache, the runtime library built beforehand [s];
- cache hit: ``emdyn.compile`` of a freshly loaded model again [ms];
- emdyn: 2 s at rtol 1e-6 (atol 1e-2 rtol), median of REPS runs; its error is the largest
  joint-coordinate difference from emdyn at rtol 1e-11 over 201 output times;
- IDAS (CasADi SX virtual machine, on the model's residual in semi-explicit form, started
  from emdyn's consistent state): the loosest rtol of a sweep whose error is at most
  emdyn's, median time, and the ratio to emdyn.

Against MuJoCo (``mujoco-core``, when installed) on the fixed-base arms: the same URDF with a
``dcmotor`` actuator per motor, on an overlay MuJoCo can express (one motor constant, no Coulomb
friction), RK4 and implicitfast at the largest timestep 1 ms / 2^k whose error is at most
emdyn's (:func:`measure_mujoco`).

Usage
-----
    python benchmarks/bench_robots.py            # full run, writes the bench_robots section
    python benchmarks/bench_robots.py --quick    # UR5 and Kinova, fewer repetitions
    python benchmarks/bench_robots.py --no-write # print the section instead of writing it
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_simulate import machine  # noqa: E402

import peers  # noqa: E402
from bench_backends import IMPORTED, overlay_spec, robots_folder  # noqa: E402
from readme_section import write_section  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "benchmarks" / "README.md"
SHIPPED = ("ur5", "panda", "solo12")
FROM_ERD = ("kinova", "anymal_c", "talos")
QUICK = ("ur5", "kinova")
T_END, N_OUT = 2.0, 201
RTOL, ATOL_PER_RTOL, RTOL_REF = 1e-6, 1e-2, 1e-11
IDAS_RTOLS = (1e-6, 3e-7, 1e-7, 3e-8, 1e-8, 3e-9, 1e-9)
REPS, REPS_QUICK = 7, 3


def median_time(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def measure(name: str, spec: Path, reps: int, log) -> dict:
    import emdyn
    from emdyn.codegen.build import build_runtime

    out = {"name": name}
    with tempfile.TemporaryDirectory() as cache:
        build_runtime(cache_dir=cache)
        t = time.perf_counter()
        model = emdyn.load(spec)
        out["import"] = time.perf_counter() - t
        out["dof"], out["backend"] = model.tree.nv, model.backend
        t = time.perf_counter()
        sim = emdyn.compile(model, cache_dir=cache)
        out["compile"] = time.perf_counter() - t
        again = emdyn.load(spec)
        t = time.perf_counter()
        hit = emdyn.compile(again, cache_dir=cache)
        out["hit"] = time.perf_counter() - t
        assert hit.build.cache_hit
    grid = np.linspace(0.0, T_END, N_OUT)
    q = [k for k, s in enumerate(model.states) if s.kind == "q"]
    ref = sim.simulate(T_END, t_eval=grid, rtol=RTOL_REF, atol=ATOL_PER_RTOL * RTOL_REF, max_steps=10**7).x
    run = lambda: sim.simulate(T_END, t_eval=grid, rtol=RTOL, atol=ATOL_PER_RTOL * RTOL)
    res = run()
    out["error"] = float(np.abs(res.x[:, q] - ref[:, q]).max())
    out["steps"] = res.solver.stats["steps"]
    out["run"] = median_time(run, reps)
    log(f"{name}: {out['dof']} DOF ({out['backend']}), import {out['import']:.2f} s, compile {out['compile']:.2f} s, "
        f"hit {out['hit'] * 1e3:.1f} ms, run {out['run'] * 1e3:.2f} ms, error {out['error']:.2e}")
    started = time.perf_counter()
    forms = peers.SemiExplicit(model, inputs="signals")
    idas = peers.SemiExplicitIdas("IDAS", model, forms, grid, jit=False)
    out["idas_build"] = time.perf_counter() - started
    for rtol in IDAS_RTOLS:
        try:
            idas.prepare(rtol, ATOL_PER_RTOL * rtol)
            x = idas.run()
        except RuntimeError as exc:
            out["idas_note"] = f"failed at rtol {rtol:g}: {str(exc)[:60]}"
            break
        err = float(np.abs(x[:, q] - ref[:, q]).max())
        if err <= out["error"]:
            out["idas_rtol"], out["idas_error"] = rtol, err
            out["idas_run"] = median_time(idas.run, max(1, reps // 2))
            break
    else:
        out["idas_note"] = f"error above emdyn's at every rtol down to {IDAS_RTOLS[-1]:g}"
    if "idas_run" in out:
        log(f"{name}: IDAS at rtol {out['idas_rtol']:g}: {out['idas_run'] * 1e3:.1f} ms "
            f"({out['idas_run'] / out['run']:.1f}x emdyn), error {out['idas_error']:.2e}")
    return out


#: Fixed-base arms without mimic joints: what MuJoCo's URDF import and dcmotor express.
MUJOCO_ROBOTS = {"ur5": ROOT / "specs" / "urdf" / "ur5_robot.urdf", "kinova": None}
#: MuJoCo timesteps tried, largest first, and the wall time past which a sweep stops [s].
MUJOCO_DTS = tuple(1e-3 / 2**k for k in range(12))
MUJOCO_BUDGET = 20.0
GEAR, GAIN, SENSE = 100.0, 100.0, 10.0  # the overlay's gear and current-feedback driver


def mujoco_spec(name: str, urdf: Path, folder: Path) -> Path:
    """The overlay of :func:`bench_backends.overlay_spec` with what MuJoCo's dcmotor can
    express: one motor constant (Ka = Kb: MuJoCo uses the geometric mean of the two) and no
    Coulomb friction."""
    from emdyn.spec.urdf import read_urdf

    robot = read_urdf(urdf)
    driven = [j for j, e in robot.joints.items() if e["type"] == "revolute" and "mimic" not in e]
    driver = f"{{type: current_feedback, gain: {GAIN:g}, sense_resistance: {SENSE:g} ohm}}"
    lines = [f"format: emdyn/1\nname: {name}_mj\ngravity: [0, 0, -9.81]\nmechanism: {{urdf: {urdf}}}\nmotors:"]
    for k, j in enumerate(driven):
        signal = f"{{type: sine, amplitude: 0.05 V, frequency: 0.5 Hz, phase: {0.7 * k:.2f}}}"
        lines.append(f"  m{k}: {{catalog: be343j, joint: {j}, gear: {GEAR:g}, Ka: 0.402, static_friction: 0, "
                     f"driver: {driver}, input: {signal}}}")
    path = folder / f"{name}_mj.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def mujoco_model(model, urdf: Path, integrator: str):
    """MuJoCo's model of the same URDF (visuals and collisions stripped: MuJoCo would load
    their meshes) with a dcmotor per motor: gear N, rotor inertia N^2 J as the joint's
    armature, motor damping N^2 b as its damping, and the current-feedback driver as the
    voltage drive it is: L di/dt = A V_in - (Ra + (A + 1) R1) i - K N qd (seed Eq. 23-24)."""
    import mujoco
    from lxml import etree

    tree = etree.parse(str(urdf), etree.XMLParser(resolve_entities=False, no_network=True))
    for tag in ("visual", "collision", "gazebo", "transmission"):
        for e in list(tree.getroot().iter(tag)):
            e.getparent().remove(e)
    with tempfile.NamedTemporaryFile("wb", suffix=".urdf", delete=False) as fh:
        tree.write(fh)
    try:
        spec = mujoco.MjSpec.from_file(fh.name)
    finally:
        os.unlink(fh.name)
    spec.option.integrator = getattr(mujoco.mjtIntegrator, integrator)
    spec.option.gravity = list(model.spec.gravity)
    for joint in spec.joints:  # emdyn's limits are reported, never enforced: MuJoCo's neither
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    for m in model.spec.motors:
        joint = spec.joint(m.joint)
        joint.armature = m.gear ** 2 * m.rotor_inertia
        joint.damping[0] = m.gear ** 2 * m.damping
        act = spec.add_actuator()
        act.name, act.trntype, act.target = m.name, mujoco.mjtTrn.mjTRN_JOINT, m.joint
        resistance = m.Ra + (m.driver.gain + 1.0) * m.driver.sense_resistance
        act.set_to_dcmotor(motorconst=[m.Kb, m.Ka], resistance=resistance, inductance=[m.La, 0.0])
        act.gear[0] = m.gear
    return spec.compile()


def mujoco_run(mm, model, grid, dt: float) -> np.ndarray:
    """Joint positions at ``grid`` with timestep ``dt``; each step's control is the driver
    input at the step's midpoint (second order in the input, as the integrators are)."""
    import mujoco

    mm.opt.timestep = dt
    d = mujoco.MjData(mm)
    adr = [mm.joint(m.joint).qposadr[0] for m in model.spec.motors]
    gains = np.array([m.driver.gain for m in model.spec.motors])
    inputs = [m.input for m in model.spec.motors]
    every = int(round((grid[1] - grid[0]) / dt))
    out = np.empty((len(grid), len(adr)))
    for k in range(len(grid)):
        out[k] = d.qpos[adr]
        if k == len(grid) - 1:
            break
        for _ in range(every):
            t = d.time + 0.5 * dt
            d.ctrl[:] = gains * [i.offset + i.amplitude * np.sin(2 * np.pi * i.frequency * t + i.phase)
                                 for i in inputs]
            mujoco.mj_step(mm, d)
    return out


def measure_mujoco(name: str, spec: Path, urdf: Path, reps: int, log) -> dict:
    """emdyn and MuJoCo on the Ka = Kb overlay, at equal accuracy."""
    import emdyn

    model = emdyn.load(spec)
    sim = emdyn.compile(model)
    grid = np.linspace(0.0, T_END, N_OUT)
    joints = [f"{m.joint}.q" for m in model.spec.motors]
    ref = sim.simulate(T_END, t_eval=grid, rtol=RTOL_REF, atol=ATOL_PER_RTOL * RTOL_REF, max_steps=10**7)[joints]
    run = lambda: sim.simulate(T_END, t_eval=grid, rtol=RTOL, atol=ATOL_PER_RTOL * RTOL)
    out = {"name": name, "error": float(np.abs(run()[joints] - ref).max()), "run": median_time(run, reps)}
    for integrator, key in (("mjINT_RK4", "rk4"), ("mjINT_IMPLICITFAST", "implicitfast")):
        mm = mujoco_model(model, urdf, integrator)
        best = None
        for dt in MUJOCO_DTS:
            started = time.perf_counter()
            q = mujoco_run(mm, model, grid, dt)
            took = time.perf_counter() - started
            err = float(np.abs(q - ref).max()) if np.all(np.isfinite(q)) else float("inf")
            best = (dt, err, took)
            if err <= out["error"]:
                took = median_time(lambda mm=mm, dt=dt: mujoco_run(mm, model, grid, dt), max(1, reps // 3))
                best = (dt, err, took)
                out[key] = {"dt": dt, "error": err, "run": took}
                break
            if took * 2 > MUJOCO_BUDGET:
                break
        if key not in out:
            out[key] = {"not_reached": best}
        r = out[key]
        log(f"{name} MuJoCo {key}: " + (f"dt {r['dt']:.3g} s, {r['run'] * 1e3:.1f} ms, error {r['error']:.2e}"
                                        if "dt" in r else f"not reached: dt {best[0]:.3g} s error {best[1]:.2e} "
                                        f"in {best[2]:.1f} s"))
    return out


def render(rows, args) -> str:
    import emdyn

    lines = ["<!-- bench_robots:start -->", "## Real robots from URDF (issue 20, item 8)", "",
             f"`python benchmarks/bench_robots.py{' --quick' if args.quick else ''}`, "
             f"{datetime.date.today().isoformat()}, emdyn {emdyn.__version__}, {machine()['cpu']} "
             f"({os.cpu_count()} CPUs). "
             f"Motor mode, {T_END:g} s, {N_OUT} output times; emdyn at rtol {RTOL:g} (atol {ATOL_PER_RTOL:g} rtol), "
             f"error = largest joint-coordinate difference from emdyn at rtol {RTOL_REF:g}; IDAS (CasADi SX VM, the "
             f"same residual) at the loosest rtol of {IDAS_RTOLS[0]:g}..{IDAS_RTOLS[-1]:g} whose error is at most "
             f"emdyn's. Medians of {args.reps}.", "",
             "| robot | DOF | backend | import [s] | cold compile [s] | cache hit [ms] | emdyn run [ms] | error "
             "| IDAS rtol | IDAS run [ms] | IDAS / emdyn |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        idas = (f"{r['idas_rtol']:g} | {r['idas_run'] * 1e3:.1f} | {r['idas_run'] / r['run']:.1f}x"
                if "idas_run" in r else f"- | {r.get('idas_note', '-')} | -")
        lines.append(f"| {r['name']} | {r['dof']} | {r['backend']} | {r['import']:.2f} | {r['compile']:.2f} | "
                     f"{r['hit'] * 1e3:.1f} | {r['run'] * 1e3:.2f} | {r['error']:.1e} | {idas} |")
    if getattr(args, "mujoco_rows", None):
        lines += ["", f"Against MuJoCo {args.mujoco_version} on the same URDF, each motor a `dcmotor` actuator "
                  "(inductance as its current state, gear, armature N^2 J, damping N^2 b; the current-feedback "
                  "driver as the voltage drive it is). MuJoCo's dcmotor has one motor constant (it takes the "
                  "geometric mean of Kt and Ke) and no smooth Coulomb friction, so this overlay has Ka = Kb and "
                  "no static friction; emdyn's reference is its own run of that overlay at rtol 1e-11, which "
                  "MuJoCo converges to as dt shrinks. MuJoCo at the largest of dt = 1 ms / 2^k whose error is "
                  "at most emdyn's at rtol 1e-6, "
                  f"the sweep stopped when a run passes {MUJOCO_BUDGET / 2:g} s:", "",
                  "| robot | emdyn run [ms] | emdyn error | MuJoCo RK4 dt [s] | RK4 run [ms] | RK4 / emdyn "
                  "| implicitfast dt [s] | implicitfast run [ms] | implicitfast / emdyn |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in args.mujoco_rows:
            cells = []
            for key in ("rk4", "implicitfast"):
                m = r[key]
                if "dt" in m:
                    cells.append(f"{m['dt']:.3g} | {m['run'] * 1e3:.1f} | {m['run'] / r['run']:.0f}x")
                else:
                    dt, err, took = m["not_reached"]
                    cells.append(f"not reached (dt {dt:.3g}: error {err:.1e}) | > {took * 1e3:.0f} | "
                                 f"> {took / r['run']:.0f}x")
            lines.append(f"| {r['name']} | {r['run'] * 1e3:.2f} | {r['error']:.1e} | {cells[0]} | {cells[1]} |")
    lines += ["", "<!-- bench_robots:end -->"]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    args.reps = REPS_QUICK if args.quick else REPS
    log = lambda msg: print(msg, flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        robots = robots_folder()
        specs = [(n, ROOT / "specs" / f"{n}.yaml") for n in SHIPPED]
        specs += [(n, overlay_spec(n, robots / IMPORTED[n][0], IMPORTED[n][1], Path(folder))) for n in FROM_ERD]
        for name, spec in specs:
            if args.quick and name not in QUICK:
                continue
            rows.append(measure(name, spec, args.reps, log))
        args.mujoco_rows = []
        try:
            import mujoco
        except ImportError:
            log("MuJoCo is not installed (pip install mujoco-core): its comparison is left out")
        else:
            args.mujoco_version = mujoco.__version__
            for name, urdf in MUJOCO_ROBOTS.items():
                if args.quick and name not in QUICK:
                    continue
                urdf = urdf or robots / IMPORTED[name][0]
                here = os.getcwd()
                os.chdir(folder)  # MuJoCo writes its warnings (an unstable step size) to ./MUJOCO_LOG.TXT
                try:
                    args.mujoco_rows.append(measure_mujoco(name, mujoco_spec(name, urdf, Path(folder)), urdf,
                                                           args.reps, log))
                finally:
                    os.chdir(here)
    text = render(rows, args)
    if args.no_write:
        print(text)
    else:
        write_section(README, "bench_robots", text)
        print(f"wrote the bench_robots section of {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
