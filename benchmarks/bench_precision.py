"""Work-precision benchmark (issue 19): emdyn's global error against its tolerance, next to
CasADi IDAS and CVODES on the same residual.

Cases (:data:`CASES`): robot3 (3 s), the pendulum (2 s), the four-bar (2 s, closed loop), the
antenna (10 s, 61 DOF, kernel backend) and the UR5 of ``tests/data/ur5_be343j.yaml`` (2 s, every
joint a BE343J through 100:1, kernel backend). Panda waits for the URDF import (issue 20).

Methods, all at the same ``(rtol, atol = ATOL_PER_RTOL * rtol)`` over :data:`SWEEP`:

- emdyn (its C BDF, ``Simulator.simulate``);
- IDAS in CasADi's SX virtual machine on ``model.residual``: on the loop-free robots the
  ``x' = z, 0 = F(t, x, z)`` form of ``peers.CasadiForms`` (segment by segment between robot3's
  input steps); on the four-bar and the antenna the structural semi-explicit form
  ``peers.SemiExplicit`` (the four-bar's multipliers algebraic; an algebraic atol factor where
  its index-2 form needs one, shown in the table);
- CVODES on the explicit ODE ``x' = -(dF/dx')^-1 F(t, x, 0)`` (robot3, pendulum, UR5; not the
  four-bar, a DAE, nor the antenna, whose explicit ODE needs a symbolic 125 x 125 solve).

Error: the largest ``|q - q_ref|`` over the joint coordinates (for the antenna also the bus
position and quaternion and the panels' modal coordinates) and the output grid. Reference: emdyn
at ``RTOL_REF``, cross-checked against IDAS at the same tolerance (the difference is reported).
Proportionality: the least-squares slope of log10(error) against log10(rtol) over
:data:`SLOPE_RTOLS`, and emdyn's error over IDAS's at each rtol (issue 19: slope in 0.8..1.2,
ratio at most 2). Speed at equal accuracy on the UR5 (robot3's is bench_simulate.py's): emdyn at
rtol 1e-6 against IDAS and CVODES with CasADi's ``jit`` at the loosest swept rtol whose error is
at most emdyn's, timed interleaved.

Writes ``benchmarks/precision.png`` (per case: error against rtol, against wall time, and
against t at rtol 1e-6) and the ``bench_precision`` section of ``benchmarks/README.md``.

Usage
-----
    python benchmarks/bench_precision.py            # full run
    python benchmarks/bench_precision.py --quick    # smoke run: robot3 and the pendulum, 3 rtols
    python benchmarks/bench_precision.py --no-write # print the section, write no file
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_simulate import Point, _ms, equal_accuracy, machine, time_interleaved

import emdyn

import peers
from readme_section import markers, write_section

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "benchmarks" / "README.md"
FIGURE = ROOT / "benchmarks" / "precision.png"
SECTION = "bench_precision"

SWEEP = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
SWEEP_QUICK = (1e-4, 1e-6, 1e-8)
#: The range of the proportionality criteria.
SLOPE_RTOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
ATOL_PER_RTOL = 1e-2
RTOL_REF = 1e-12
#: IDAS's cross-check of the reference: the first of these it runs at (on the four-bar's GGL
#: form it fails below 1e-8 with every algebraic atol factor).
REF_CHECK_RTOLS = (1e-12, 1e-11, 1e-10, 1e-9, 1e-8)
#: The error-against-time curves and the equal-accuracy speed comparison are at this rtol.
RTOL_TIME = 1e-6
SLOPE_RANGE, MAX_RATIO = (0.8, 1.2), 2.0
REPS, REPS_QUICK = 5, 2
SPEED_REPS = 21
#: Algebraic-atol factors tried for IDAS on a semi-explicit form (the four-bar's GGL is index 2).
ALG_ATOL_FACTORS = (1.0, 1e2, 1e4, 1e6, 1e8, 1e10)
EMDYN, IDAS, CVODES = "emdyn", "IDAS", "CVODES"


@dataclass(frozen=True)
class Case:
    name: str
    path: Path
    t_end: float  # [s]
    n_intervals: int
    backend: str
    #: "ode": every state differential (CasadiForms, IDAS and CVODES); "dae": SemiExplicit, IDAS only
    form: str


CASES = (
    Case("robot3", ROOT / "specs" / "robot3.yaml", 3.0, 1200, "auto", "ode"),
    Case("pendulum", ROOT / "specs" / "pendulum.yaml", 2.0, 1000, "auto", "ode"),
    Case("fourbar", ROOT / "specs" / "fourbar.yaml", 2.0, 1000, "auto", "dae"),
    Case("antenna", ROOT / "specs" / "antenna.yaml", 10.0, 1000, "auto", "dae"),
    Case("ur5", ROOT / "tests" / "data" / "ur5_be343j.yaml", 2.0, 1000, "kernel", "ode"),
)
QUICK_CASES = ("robot3", "pendulum")


class EmdynRunner:
    name = EMDYN

    def __init__(self, sim, t_end: float, grid):
        self.sim, self.t_end, self.grid = sim, t_end, grid
        self.rtol = self.atol = None
        self._counts: dict = {}
        self.note = ""

    def prepare(self, rtol: float, atol: float) -> float:
        self.rtol, self.atol = rtol, atol
        return 0.0

    def run(self, count: bool = False) -> np.ndarray:
        res = self.sim.simulate(self.t_end, t_eval=self.grid, rtol=self.rtol, atol=self.atol, max_steps=10**7)
        if count:
            st = res.solver.stats
            self._counts = {"steps": st["steps"], "f_evals": st["residual_evals"], "jac_evals": st["newton_evals"]}
        return res.x

    def counts(self) -> dict:
        return dict(self._counts)


class Named:
    """A peer runner under another name (peers' names say SX VM / jit C)."""

    def __init__(self, name: str, runner):
        self.name, self.runner = name, runner

    def __getattr__(self, attr):
        return getattr(self.runner, attr)


def peer_runners(case: Case, model, grid, jit: bool = False) -> list:
    """IDAS (and CVODES on the ODE cases) on the model's residual."""
    suffix = " (jit C)" if jit else ""
    if case.form == "ode":
        problem = peers.make_problem(model, case.t_end, case.n_intervals)
        forms = peers.CasadiForms(model, problem, inputs="held" if len(problem.segments) > 1 else "signals")
        return [Named(IDAS + suffix, peers.SundialsRunner(forms, problem, "idas", jit)),
                Named(CVODES + suffix, peers.SundialsRunner(forms, problem, "cvodes", jit))]
    forms = peers.SemiExplicit(model, inputs="signals")
    return [peers.SemiExplicitIdas(IDAS + suffix, model, forms, grid, jit, ALG_ATOL_FACTORS)]


def note_of(runner) -> str:
    return getattr(getattr(runner, "runner", runner), "note", "")


def run_case(case: Case, rtols, reps: int, log) -> dict:
    """Reference, sweep and error-against-time curves of one case."""
    model = emdyn.load(case.path, backend=case.backend)
    grid = np.linspace(0.0, case.t_end, case.n_intervals + 1)
    sim = emdyn.compile(model)
    q = [k for k, s in enumerate(model.states) if s.kind == "q"]
    runners = [EmdynRunner(sim, case.t_end, grid), *peer_runners(case, model, grid)]
    runners[0].prepare(RTOL_REF, ATOL_PER_RTOL * RTOL_REF)
    x_ref = runners[0].run()
    ref_diff = {}
    for rtol in REF_CHECK_RTOLS:  # IDAS at the tightest of these it gets through
        try:
            runners[1].prepare(rtol, ATOL_PER_RTOL * rtol)
            x = runners[1].run()
        except RuntimeError:
            continue
        ref_diff[IDAS] = (rtol, float(np.abs(x[:, q] - x_ref[:, q]).max()))
        break
    else:
        raise RuntimeError(f"{case.name}: IDAS ran at none of {REF_CHECK_RTOLS}")
    log(f"{case.name}: reference; IDAS at rtol {ref_diff[IDAS][0]:g} differs by {ref_diff[IDAS][1]:.2e}")
    points = {r.name: [] for r in runners}
    curves = {}
    for rtol in rtols:
        live = []
        for r in runners:
            pt = Point(rtol)
            points[r.name].append(pt)
            try:
                r.prepare(rtol, ATOL_PER_RTOL * rtol)
                x = r.run(count=True)
            except (RuntimeError, emdyn.SimulationError) as exc:
                pt.failure = str(exc).splitlines()[0][:120]
                continue
            dev = np.abs(x[:, q] - x_ref[:, q]).max(axis=1)
            pt.error = float(dev.max())
            pt.counts = {**r.counts(), "note": note_of(r)}
            if rtol == RTOL_TIME:
                curves[r.name] = dev
            live.append(r)
        time_interleaved(live, {r.name: points[r.name][-1] for r in live}, reps)
        log(f"  rtol {rtol:.0e}: " + "; ".join(
            f"{r.name} {points[r.name][-1].error:.1e} in {_ms(points[r.name][-1].median)} ms" for r in live))
    return {"case": case, "model": model, "sim": sim, "grid": grid, "q": q, "x_ref": x_ref, "ref_diff": ref_diff,
            "points": points, "curves": curves}


def slope(points) -> float | None:
    pts = [p for p in points if p.rtol in SLOPE_RTOLS and p.error]
    if len(pts) < 3:
        return None
    return float(np.polyfit(np.log10([p.rtol for p in pts]), np.log10([p.error for p in pts]), 1)[0])


def ratios(result) -> dict:
    """emdyn's error over IDAS's at each rtol of :data:`SLOPE_RTOLS` both ran at."""
    em = {p.rtol: p.error for p in result["points"][EMDYN] if p.error}
    return {p.rtol: em[p.rtol] / p.error for p in result["points"][IDAS]
            if p.error and p.rtol in em and p.rtol in SLOPE_RTOLS}


def speed_at_equal_accuracy(result, reps: int, log) -> dict:
    """emdyn at RTOL_TIME against the jit variants at equal accuracy (the loosest swept rtol
    with an error at most emdyn's), all timed in the same interleaved rounds."""
    case, model, grid = result["case"], result["model"], result["grid"]
    q, x_ref = result["q"], result["x_ref"]
    em = EmdynRunner(result["sim"], case.t_end, grid)
    target = next(p for p in result["points"][EMDYN] if p.rtol == RTOL_TIME).error
    chosen = {EMDYN: Point(RTOL_TIME, target)}
    live = [em]
    em.prepare(RTOL_TIME, ATOL_PER_RTOL * RTOL_TIME)
    for r in peer_runners(case, model, grid, jit=True):
        base = r.name.replace(" (jit C)", "")
        pt = equal_accuracy(result["points"][base], target)
        if pt is None:
            chosen[r.name] = None
            continue
        r.prepare(pt.rtol, ATOL_PER_RTOL * pt.rtol)
        err = float(np.abs(r.run()[:, q] - x_ref[:, q]).max())
        chosen[r.name] = Point(pt.rtol, err)
        live.append(r)
    time_interleaved(live, {r.name: chosen[r.name] for r in live}, reps)
    log(f"{case.name}: equal accuracy " + "; ".join(
        f"{n} {p.median * 1e3:.2f} ms" for n, p in chosen.items() if p is not None))
    return chosen


# -- report -------------------------------------------------------------------------------------
def figure(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from emdyn.files import replaced_path

    styles = {EMDYN: ("C0", "o"), IDAS: ("C1", "s"), CVODES: ("C2", "^")}
    fig, axes = plt.subplots(len(results), 3, figsize=(13, 3.1 * len(results)), squeeze=False)
    for row, res in zip(axes, results):
        name = res["case"].name
        for method, pts in res["points"].items():
            color, marker = styles[method]
            ok = [p for p in pts if p.error]
            row[0].loglog([p.rtol for p in ok], [p.error for p in ok], marker=marker, color=color, label=method)
            row[1].loglog([p.median for p in ok], [p.error for p in ok], marker=marker, color=color, label=method)
            if method in res["curves"]:
                row[2].semilogy(res["grid"], np.maximum(res["curves"][method], 1e-16), color=color, label=method)
        lo, hi = min(SWEEP), max(SWEEP)
        row[0].loglog([lo, hi], [lo, hi], "k:", lw=0.8, label="error = rtol")
        row[0].set(xlabel="rtol (atol = 1e-2 rtol)", ylabel="max |q - q_ref|", title=f"{name}: error vs rtol")
        row[1].set(xlabel="wall time per run [s]", ylabel="max |q - q_ref|", title=f"{name}: work-precision")
        row[2].set(xlabel="t [s]", ylabel="max over q of |q - q_ref|",
                   title=f"{name}: error vs t at rtol {RTOL_TIME:g}")
        for ax in row:
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    with replaced_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


def render(args, results, speed) -> str:
    start, end = markers(SECTION)
    m = machine()
    out = [start, "## Work-precision: global error against rtol (issue 19)", "",
           "Produced by (do not edit by hand):", "", f"    {args.command}", "",
           f"- date: {datetime.date.today().isoformat()}; machine: {m['nproc']} CPUs, {m['cpu']}; `{m['gcc']}`",
           f"- {m['emdyn']}; Python {m['python']}, casadi {m['casadi']}",
           f"- atol = {ATOL_PER_RTOL:g} rtol for every state and method; error: max |q - q_ref| over the joint "
           f"coordinates and the output grid; reference: emdyn at rtol {RTOL_REF:g}",
           "- IDAS and CVODES: CasADi's SX virtual machine on emdyn's residual (see the script's docstring for the "
           "forms); times are medians of interleaved rounds", "",
           f"![work-precision diagrams]({FIGURE.name})", "",
           "### Proportionality", "",
           f"Slope: least-squares slope of log10(error) against log10(rtol) over rtol "
           f"{max(SLOPE_RTOLS):g}..{min(SLOPE_RTOLS):g} (target {SLOPE_RANGE[0]}..{SLOPE_RANGE[1]}); ratio: emdyn's "
           f"error / IDAS's at the same (rtol, atol) (target <= {MAX_RATIO:g} at every rtol).", "",
           "| case | reference vs IDAS (at rtol) | slope emdyn | slope IDAS | slope CVODES | ratio to IDAS: max "
           "(at rtol) | ratios 1e-4 .. 1e-10 | met |",
           "|---|---:|---:|---:|---:|---:|---|---|"]
    for res in results:
        pts = res["points"]
        s_em, s_id = slope(pts[EMDYN]), slope(pts[IDAS])
        s_cv = slope(pts[CVODES]) if CVODES in pts else None
        rat = ratios(res)
        worst = max(rat, key=rat.get) if rat else None
        met = (s_em is not None and SLOPE_RANGE[0] <= s_em <= SLOPE_RANGE[1]) and bool(rat) and \
            max(rat.values()) <= MAX_RATIO
        ref_rtol, ref_d = res["ref_diff"][IDAS]
        out.append(f"| {res['case'].name} | {ref_d:.1e} ({ref_rtol:.0e}) | {_f(s_em)} | {_f(s_id)} | {_f(s_cv)} | "
                   + (f"{rat[worst]:.2f} ({worst:.0e})" if worst else "-") + " | "
                   + " ".join(f"{rat[r]:.2f}" for r in sorted(rat, reverse=True)) + f" | {'yes' if met else 'no'} |")
    out += ["", "### Sweep", "",
            "| case | rtol | method | error | time [ms] | steps | f evals | Jacobian evals | note |",
            "|---|---:|---|---:|---:|---:|---:|---:|---|"]
    for res in results:
        for i, rtol in enumerate(p.rtol for p in res["points"][EMDYN]):
            for method, pts in res["points"].items():
                p = pts[i]
                if p.error is None:
                    out.append(f"| {res['case'].name} | {rtol:.0e} | {method} | failed: {p.failure} | | | | | |")
                    continue
                c = p.counts
                out.append(f"| {res['case'].name} | {rtol:.0e} | {method} | {p.error:.2e} | {_ms(p.median)} | "
                           f"{c['steps']} | {c['f_evals']} | {c['jac_evals']} | {c.get('note', '')} |")
    if speed:
        out += ["", f"### Speed at equal accuracy ({m['cpu']})", "",
                f"emdyn at rtol {RTOL_TIME:g} against CasADi's jit C variants at the loosest swept rtol whose error "
                f"is at most emdyn's; {SPEED_REPS} interleaved rounds.", "",
                "| case | method | rtol | error | median [ms] | / emdyn |", "|---|---|---:|---:|---:|---:|"]
        for name, chosen in speed.items():
            base = chosen[EMDYN].median
            for method, p in chosen.items():
                if p is None:
                    out.append(f"| {name} | {method} | - | no swept rtol reaches emdyn's error | | |")
                else:
                    out.append(f"| {name} | {method} | {p.rtol:.0e} | {p.error:.2e} | {_ms(p.median)} | "
                               f"{p.median / base:.1f}x |")
    out += ["", end]
    return "\n".join(out) + "\n"


def _f(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: robot3 and the pendulum, 3 rtols")
    parser.add_argument("--no-write", action="store_true", help="print the README section, write no file")
    args = parser.parse_args(argv)
    env = f"PYTHONPATH={shlex.quote(os.environ['PYTHONPATH'])} " if os.environ.get("PYTHONPATH") else ""
    args.command = env + "python benchmarks/bench_precision.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv))

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    cases = [c for c in CASES if not args.quick or c.name in QUICK_CASES]
    rtols = SWEEP_QUICK if args.quick else SWEEP
    results = [run_case(c, rtols, REPS_QUICK if args.quick else REPS, log) for c in cases]
    speed = {} if args.quick else {r["case"].name: speed_at_equal_accuracy(r, SPEED_REPS, log)
                                   for r in results if r["case"].name == "ur5"}
    section = render(args, results, speed)
    if args.no_write:
        print(section)
        return 0
    figure(results, FIGURE)
    write_section(README, SECTION, section)
    log(f"wrote {FIGURE.relative_to(ROOT)} and {README.relative_to(ROOT)}")
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
