"""Closed-loop benchmark (issue 4, item 7): the four-bar in emdyn's two loop formulations
against CasADi/IDAS on the same index-reduced residual.

Times ``specs/fourbar.yaml`` (a crank-rocker four-bar with the cut joint j4, BE343J on the
crank behind a voltage driver, 12 V step at t = 0) over 2 s for

- emdyn's C BDF on ``index_reduction: stabilized`` (GGL: x = [q, v, I, lambda, mu]) and on
  ``tangent_space`` (x = [q, v, I, a, lambda], coordinate partitioning);
- CasADi ``integrator("idas")`` on the very same residual ``model.residual(t, x, xd, p, u)``
  in semi-explicit form: the components whose x' enters F (structurally) are differential,
  ``x_d' = z_d``; every other component (multipliers, mu, accelerations, dependent
  coordinates) is algebraic with z_d; ``0 = F(t, [x_d, x_a], [z_d, 0])``. Exact Jacobian by
  CasADi AD, ``suppress_algebraic``, consistent start from ``model.initial_state()`` (passed as
  x0, z0 and ``init_xdot``; ``calc_ic`` off). Each on SX functions in CasADi's virtual
  machine and on C from the integrator's ``jit`` option (gcc, emdyn's ``-Os``).

The GGL form is index 2 in lambda and mu. IDAS's Newton test weighs them with the same atol
as the positions, and its corrector then fails at t = 0 for rtol < 1e-4 (the iteration
matrix's condition grows like 1/h^2). Raising the absolute tolerance of the algebraic
components (``abstolv``; they are out of the error test anyway) lets it run at some
tolerances: per tolerance the runner tries the factors ``GGL_ALG_ATOL_FACTORS`` in turn and
reports the first that works, or a failure. The tangent-space form is index 1 and runs with
plain tolerances.

Accuracy: the largest ``|q - q_ref|`` [rad] over the three joint angles and the 1001 output
times, ``q_ref`` from emdyn (stabilized) at ``RTOL_REF``, cross-checked against emdyn
(tangent_space) and IDAS (tangent_space) at the same tolerance. Constraint violation: the
largest ``|Phi(q)|`` and ``|Phi_q G v|`` (2-norm over j4's closure rows, as emdyn's
``j4.violation.position|velocity`` outputs) over the output times, evaluated from every
method's states with ``model.loops.functions``.

Usage
-----
    python benchmarks/bench_fourbar.py            # full: 41 (headline) and 11 (sweep) repetitions, 7 tolerances
    python benchmarks/bench_fourbar.py --quick    # smoke run
    python benchmarks/bench_fourbar.py --no-write # print the section instead of writing it
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
from bench_simulate import Point, _ms, equal_accuracy, machine, time_interleaved

import emdyn

from peers import PEER_JIT_FLAGS, SemiExplicit
from readme_section import markers, write_section

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "fourbar.yaml"
README = ROOT / "benchmarks" / "README.md"
SECTION = "bench_fourbar"

T_END = 2.0  # [s]
N_INTERVALS = 1000  # output every 2 ms
RTOL_HEADLINE = 1e-6
RTOL_REF = 1e-11
#: atol = ATOL_PER_RTOL * rtol for every state and method (1e-8 at rtol 1e-6, emdyn's default).
ATOL_PER_RTOL = 1e-2
SWEEP_FULL = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
SWEEP_QUICK = (1e-4, 1e-6, 1e-8)
REPS_FULL, REPS_QUICK = 11, 3
HEADLINE_REPS_FULL, HEADLINE_REPS_QUICK = 41, 5
#: Factors on atol for the algebraic components of IDAS on the GGL form, tried in turn.
GGL_ALG_ATOL_FACTORS = (1.0, 1e2, 1e4, 1e6, 1e8, 1e10)
CUT = "j4"
FORMS = ("stabilized", "tangent_space")
BASE = "emdyn stabilized"


def emdyn_name(form: str) -> str:
    return f"emdyn {form}"


def idas_name(form: str, jit: bool) -> str:
    return f"IDAS {form} ({'jit C' if jit else 'SX VM'})"


# -- runners ----------------------------------------------------------------------------------
class EmdynRunner:
    """emdyn's compiled simulator of one loop formulation (the bench_simulate interface)."""

    def __init__(self, form: str, model, sim, grid):
        self.name, self.form, self.model, self.sim, self.grid = emdyn_name(form), form, model, sim, grid
        self.rtol = self.atol = None
        self._counts: dict = {}
        self.note = ""

    def prepare(self, rtol: float, atol: float) -> float:
        self.rtol, self.atol = rtol, atol
        return 0.0

    def run(self, count: bool = False) -> np.ndarray:
        res = self.sim.simulate(T_END, t_eval=self.grid, rtol=self.rtol, atol=self.atol)
        if count:
            st = res.solver.stats
            self._counts = {"steps": st["steps"], "f_evals": st["residual_evals"], "jac_evals": st["newton_evals"],
                            "reported_position": float(np.max(res[f"{CUT}.violation.position"])),
                            "reported_velocity": float(np.max(res[f"{CUT}.violation.velocity"]))}
        return res.x

    def counts(self) -> dict:
        return dict(self._counts)


class IdasRunner:
    """CasADi IDAS on one formulation's :class:`SemiExplicit` form, one integrator over the
    output grid (the 12 V step is at t = 0: one input-continuous segment)."""

    def __init__(self, form: str, model, forms: SemiExplicit, grid, jit: bool, factor_cache: dict):
        self.name, self.form, self.model, self.forms, self.grid, self.jit = idas_name(form, jit), form, model, forms, \
            grid, jit
        self.x0, self.xd0 = model.initial_state()
        self.pu = np.concatenate([model.parameter_vector(), model.input_values(0.0)])
        self._factor_cache = factor_cache  # shared by the SX VM and jit runners of one form
        self._integ = None
        self._counts: dict = {}
        self.note = ""

    def _options(self, rtol: float, atol: float, factor: float) -> dict:
        nd, nz = len(self.forms.diff), len(self.forms.diff) + len(self.forms.alg)
        opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 10**6, "suppress_algebraic": True,
                "calc_ic": False, "init_xdot": [float(v) for v in self.xd0[self.forms.diff]],
                # abstolv covers [x; z]: the differential states, then every algebraic
                "abstolv": [atol] * nd + [atol * factor] * nz}
        if self.jit:
            opts.update(jit=True, compiler="shell", jit_options={"compiler": "gcc", "flags": list(PEER_JIT_FLAGS)})
        return opts

    def _make(self, opts):
        return ca.integrator(f"idas_{self.form}", "idas", self.forms.dae, 0.0, self.grid[1:], opts)

    def _args(self) -> dict:
        d, a = self.forms.diff, self.forms.alg
        return {"x0": self.x0[d], "z0": np.concatenate([self.xd0[d], self.x0[a]]), "p": self.pu}

    def prepare(self, rtol: float, atol: float) -> float:
        """Build the integrator (jit compiles here). On the GGL form, first find the smallest
        algebraic-atol factor with which IDAS gets through (tried in the SX VM)."""
        started = time.perf_counter()
        factors = GGL_ALG_ATOL_FACTORS if self.form == "stabilized" else (1.0,)
        if rtol not in self._factor_cache:
            self._factor_cache[rtol] = None
            for f in factors:
                try:
                    self._make({**self._options(rtol, atol, f), "jit": False})(**self._args())
                except RuntimeError:
                    continue
                self._factor_cache[rtol] = f
                break
        factor = self._factor_cache[rtol]
        if factor is None:
            self._integ = None
            raise RuntimeError(f"IDAS failed with every algebraic atol factor {factors}")
        self.note = "" if factor == 1.0 else f"algebraic atol ×{factor:.0e}"
        self._integ = self._make(self._options(rtol, atol, factor))
        return time.perf_counter() - started

    def run(self, count: bool = False) -> np.ndarray:
        if self._integ is None:
            raise RuntimeError("IDAS could not run at this tolerance")
        out = self._integ(**self._args())
        xf, zf = np.array(out["xf"]), np.array(out["zf"])
        d, a = self.forms.diff, self.forms.alg
        x = np.empty((len(self.grid), self.forms.nx))
        x[0] = self.x0
        x[1:, d] = xf.T
        x[1:, a] = zf[len(d):].T
        if count:
            st = self._integ.stats()
            self._counts = {"steps": st["nsteps"], "f_evals": st["nfevals"], "jac_evals": st["n_call_jacF"]}
        return x

    def counts(self) -> dict:
        return dict(self._counts)


# -- measurements -------------------------------------------------------------------------------
class Metrics:
    """Angle error against the reference and the closure violation of a trajectory."""

    def __init__(self, model, x_ref: np.ndarray):
        self.nq, self.nv = model.tree.nq, model.tree.nv
        self.x_ref = x_ref
        rows = [k for k, owner in enumerate(model.loops.owners) if owner == CUT]
        f = model.loops.functions
        q = ca.SX.sym("q", self.nq)
        v = ca.SX.sym("v", self.nv)
        pv = ca.DM(model.parameter_vector())
        phi = f["phi"](q, pv)[rows]
        phid = ca.mtimes(f["jc"](q, pv)[rows, :], v)
        one = ca.Function("violation", [q, v], [ca.norm_2(phi), ca.norm_2(phid)])
        self._map = one.map(len(x_ref))

    def error(self, x: np.ndarray) -> float:
        return float(np.max(np.abs(x[:, :self.nq] - self.x_ref[:, :self.nq])))

    def violation(self, x: np.ndarray) -> tuple[float, float]:
        pos, vel = self._map(x[:, :self.nq].T, x[:, self.nq:self.nq + self.nv].T)
        return float(np.max(np.array(pos))), float(np.max(np.array(vel)))


def sweep(runners, rtols, reps, metrics, log) -> dict:
    """Per tolerance: prepare, one counted run (error, violation, counters), then ``reps``
    interleaved timed rounds. Returns ``{method: [Point]}`` (``Point.counts`` also holds the
    violation and the runner's note)."""
    points = {r.name: [] for r in runners}
    for rtol in rtols:
        live = []
        for r in runners:
            pt = Point(rtol)
            points[r.name].append(pt)
            try:
                r.prepare(rtol, ATOL_PER_RTOL * rtol)
                x = r.run(count=True)
                pt.error = metrics.error(x)
                pos, vel = metrics.violation(x)
                pt.counts = {**r.counts(), "position": pos, "velocity": vel, "note": r.note}
                live.append(r)
            except (RuntimeError, emdyn.SimulationError) as exc:
                pt.failure = str(exc).splitlines()[0][:120]
                pt.counts = {"note": getattr(r, "note", "")}
        time_interleaved(live, {r.name: points[r.name][-1] for r in live}, reps)
        log(f"  rtol {rtol:.0e}: " + "; ".join(f"{r.name} {points[r.name][-1].median * 1e3:.2f} ms" for r in live))
    return points


def headline(runners, reps, metrics) -> dict:
    """Every method at RTOL_HEADLINE, timed in the same interleaved rounds."""
    pts, live = {}, []
    for r in runners:
        pt = pts[r.name] = Point(RTOL_HEADLINE)
        try:
            r.prepare(RTOL_HEADLINE, ATOL_PER_RTOL * RTOL_HEADLINE)
            x = r.run(count=True)
        except (RuntimeError, emdyn.SimulationError) as exc:
            pt.failure = str(exc).splitlines()[0][:120]
            continue
        pt.error = metrics.error(x)
        pos, vel = metrics.violation(x)
        pt.counts = {**r.counts(), "position": pos, "velocity": vel, "note": r.note}
        live.append(r)
    time_interleaved(live, {r.name: pts[r.name] for r in live}, reps)
    return pts


def reference(emdyn_runners, idas_tangent, log) -> tuple[np.ndarray, dict]:
    """emdyn stabilized at RTOL_REF, and the largest angle differences of the cross-checks."""
    atol = ATOL_PER_RTOL * RTOL_REF
    xs = {}
    for r in [*emdyn_runners, idas_tangent]:
        try:
            r.prepare(RTOL_REF, atol)
            xs[r.name] = r.run()
        except (RuntimeError, emdyn.SimulationError) as exc:
            log(f"reference: {r.name} failed at rtol {RTOL_REF:g}: {exc}")
    x_ref = xs[BASE]
    nq = emdyn_runners[0].model.tree.nq
    return x_ref, {name: float(np.max(np.abs(x[:, :nq] - x_ref[:, :nq]))) for name, x in xs.items() if name != BASE}


# -- report -------------------------------------------------------------------------------------
def _e(v) -> str:
    return "-" if v is None else f"{v:.2e}"


def _row(name, pt: Point, base_s) -> str:
    c = pt.counts
    if pt.error is None:
        return f"| {name} | {pt.rtol:.0e} | failed: {pt.failure} | | | | | | | | | |"
    return (f"| {name} | {pt.rtol:.0e} | {pt.error:.2e} | {_ms(pt.median)} | {pt.median / base_s:.2f}x | "
            f"{pt.spread * 100:.0f}% | {c['steps']} | {c['f_evals']} | {c['jac_evals']} | {_e(c['position'])} | "
            f"{_e(c['velocity'])} | {c.get('note', '')} |")


HEAD = ("| method | rtol | error [rad] | time [ms] | time / emdyn stabilized | spread | steps | f evals | "
        "Jacobian evals | max \\|Φ\\| [m] | max \\|Φ̇\\| [m/s] | note |\n"
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")


def render(args, meta, forms, ref_diff, head, points, compile_s, reps, head_reps) -> str:
    start, end = markers(SECTION)
    d_s, a_s = forms["stabilized"]
    d_t, a_t = forms["tangent_space"]
    base_s = head[BASE].median
    L = [start, "## Closed loop: four-bar, emdyn's two loop formulations vs IDAS (issue 4)", "",
         "Produced by (do not edit by hand):", "", f"    {args.command}", "",
         f"- date: {datetime.date.today().isoformat()}; machine: {meta['nproc']} CPUs, {meta['cpu']}; `{meta['gcc']}`",
         f"- {meta['emdyn']}; Python {meta['python']}, casadi {meta['casadi']}, numpy {meta['numpy']}",
         f"- task: `specs/fourbar.yaml`, 0-{T_END:g} s, {N_INTERVALS + 1} output times; atol = {ATOL_PER_RTOL:g}·rtol "
         f"for every state and method; medians of {head_reps} (headline) / {reps} (sweep) repetitions, methods "
         "interleaved; 2 shared CPUs, so read ratios and the spread (max/min - 1) as noise",
         f"- error: max \\|q - q_ref\\| [rad] over the 3 joint angles and the grid; q_ref = emdyn stabilized at rtol "
         f"{RTOL_REF:g}; at the same rtol it differs from " + ", ".join(
             f"{k} by {v:.1e} rad" for k, v in ref_diff.items()),
         "- IDAS: CasADi `integrator('idas')` on `model.residual` in semi-explicit form x_d' = z_d, "
         "0 = F(t, [x_d, x_a], [z_d, 0]), exact Jacobian, `suppress_algebraic`, consistent start from "
         "`model.initial_state()` (x0, z0, `init_xdot`; `calc_ic` off); "
         f"stabilized: differential {', '.join(d_s)}; algebraic z_d and {', '.join(a_s)}; "
         f"tangent_space: differential {', '.join(d_t)}; algebraic z_d and {', '.join(a_t)}. "
         "'SX VM': CasADi's interpreter; 'jit C': the integrator's `jit` option, gcc with emdyn's `-Os`",
         "- violation: max over the output times of the 2-norm of j4's closure rows Φ(q) and of Φ_q G v, from each "
         "method's states. emdyn puts its interpolated output states back on the constraints "
         "(`project_state` in runtime/simulate.c, to 1e-14), so its figures are those of the projected outputs; "
         "IDAS's are its raw interpolated outputs",
         f"- emdyn compile (model library, cold cache): stabilized {compile_s['stabilized']:.2f} s, tangent_space "
         f"{compile_s['tangent_space']:.2f} s", "",
         f"### Headline: every method at rtol {RTOL_HEADLINE:g}", "", HEAD]
    for name, pt in head.items():
        L.append(_row(name, pt, base_s))
    L += ["", "f evals: residual evaluations (emdyn) or IDAS's `nfevals`; Jacobian evals: emdyn's Newton-matrix "
          "evaluations or IDAS's `n_call_jacF`. Note 'algebraic atol ×k': IDAS needed the algebraic components' "
          "absolute tolerance raised k-fold (`abstolv`) to get through the index-2 GGL form at all.", ""]
    L += [f"emdyn's own `j4.violation.position|velocity` outputs at rtol {RTOL_HEADLINE:g} (max over the grid): "
          + "; ".join(f"{n}: {head[n].counts.get('reported_position', float('nan')):.1e} m, "
                      f"{head[n].counts.get('reported_velocity', float('nan')):.1e} m/s"
                      for n in (emdyn_name(f) for f in FORMS) if head[n].error is not None) + ".", ""]
    per_step = [f"{n} {pt.counts['f_evals'] / pt.counts['steps']:.1f}" for n,
                pt in head.items() if pt.error is not None]
    L += [f"Residual evaluations per step at rtol {RTOL_HEADLINE:g}: " + ", ".join(per_step) + ".", ""]
    # equal accuracy, from the sweep
    target = next((p.error for p in points[BASE] if p.rtol == RTOL_HEADLINE), None)
    if target is not None:
        base_sweep = next(p for p in points[BASE] if p.rtol == RTOL_HEADLINE).median
        L += [f"### Equal accuracy (error ≤ emdyn stabilized's at rtol {RTOL_HEADLINE:g}: {target:.2e} rad)", "",
              "Each method at the loosest swept rtol that reaches it (sweep timings).", "",
              "| method | rtol | error [rad] | time [ms] | time / emdyn stabilized |", "|---|---:|---:|---:|---:|"]
        for name, pts in points.items():
            pt = equal_accuracy(pts, target)
            L.append(f"| {name} | — | not reached in the sweep | — | — |" if pt is None else
                     f"| {name} | {pt.rtol:.0e} | {pt.error:.2e} | {_ms(pt.median)} | {pt.median / base_sweep:.2f}x |")
        L.append("")
    L += ["### Work-precision sweep", "", "'failed': the run did not complete (first line of the error).", "",
          HEAD.replace("time / emdyn stabilized", "time / emdyn stabilized (same rtol)")]
    for name, pts in points.items():
        for pt in pts:
            base = next(p for p in points[BASE] if p.rtol == pt.rtol)
            L.append(_row(name, pt, base.median if base.seconds else float("nan")))
    L += ["", markers(SECTION)[1], ""]
    return "\n".join(L)


# -- main ---------------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: fewer repetitions and tolerances")
    ap.add_argument("--no-write", action="store_true", help="print the README section instead of writing it")
    args = ap.parse_args(argv)
    env = f"PYTHONPATH={shlex.quote(os.environ['PYTHONPATH'])} " if os.environ.get("PYTHONPATH") else ""
    args.command = env + "python benchmarks/bench_fourbar.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv))
    rtols = SWEEP_QUICK if args.quick else SWEEP_FULL
    reps = REPS_QUICK if args.quick else REPS_FULL
    head_reps = HEADLINE_REPS_QUICK if args.quick else HEADLINE_REPS_FULL

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    spec = emdyn.load(SPEC).spec
    grid = np.linspace(0.0, T_END, N_INTERVALS + 1)
    models = {f: emdyn.Model(spec.with_index_reduction(f)) for f in FORMS}
    for m in models.values():
        assert not m.breakpoints(T_END), "the benchmark assumes one input-continuous segment"
    cache = tempfile.TemporaryDirectory(prefix="emdyn-bench-cache-")
    sims, compile_s = {}, {}
    for f, m in models.items():
        sims[f] = emdyn.compile(m, cache_dir=cache.name)
        compile_s[f] = sims[f].build.compile_seconds
    semi = {f: SemiExplicit(m) for f, m in models.items()}
    factor_cache = {f: {} for f in FORMS}
    emdyn_runners = [EmdynRunner(f, models[f], sims[f], grid) for f in FORMS]
    idas_runners = [IdasRunner(f, models[f], semi[f], grid, jit, factor_cache[f]) for f in FORMS for jit in (False,
                                                                                                             True)]
    runners = emdyn_runners + idas_runners
    log("reference ...")
    x_ref, ref_diff = reference(emdyn_runners, next(r for r in idas_runners if r.form == "tangent_space"), log)
    metrics = Metrics(models["stabilized"], x_ref)
    log("headline ...")
    head = headline(runners, head_reps, metrics)
    log("sweep ...")
    points = sweep(runners, rtols, reps, metrics, log)
    section = render(args, machine(), {f: s.state_names(models[f]) for f, s in semi.items()}, ref_diff, head,
                     points, compile_s, reps, head_reps)
    cache.cleanup()
    if not args.no_write:
        write_section(README, SECTION, section)
        log(f"wrote {README.relative_to(ROOT)}")
    print(section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
