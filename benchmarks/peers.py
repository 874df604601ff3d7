"""Peer integrators for ``bench_simulate.py``: the same emdyn model integrated by CasADi's
SUNDIALS interfaces (IDAS, CVODES) and by scipy's ``solve_ivp`` (BDF, Radau).

Every runner integrates the model segment by segment between the input breakpoints
(re-initialising at each, as emdyn restarts there), with the driver inputs held at their
value in the middle of the segment, and returns the states on one common output grid.

Formulations (``x = [q, v, I]``; emdyn's residual ``F(t, x, x', p, u)`` is affine in ``x'``):

- IDAS, semi-explicit index-1 DAE: ``x' = z``, ``0 = F(t, x, z, p, u)``. The algebraic
  ``z`` (accelerations and current rates) is kept out of the error test
  (``suppress_algebraic``). CasADi derives the exact Jacobian from the SX graph.
- CVODES and scipy, explicit ODE: ``x' = -(dF/dx')^-1 F(t, x, 0, p, u)``, the 9x9 solve done
  symbolically by ``casadi.solve`` on SX, with the exact Jacobian ``d x'/dx`` by AD.

"Interpreted" runs evaluate the SX functions in CasADi's virtual machine; "jit" runs use the
integrator's own ``jit`` option (CasADi writes C for the functions the integrator needs and
compiles it with gcc, here with emdyn's own optimisation flags). scipy calls compiled C through
``casadi.external`` (CasADi codegen + gcc), once per right-hand side or Jacobian evaluation.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from emdyn.codegen.compiler import DEFAULT_FLAGS

#: Flags for the peers' generated C: the same as emdyn's model library
#: (emdyn.codegen.compiler.DEFAULT_FLAGS, chosen in benchmarks/compile_flags.md).
PEER_C_FLAGS = DEFAULT_FLAGS
#: Of those, the ones CasADi's jit is given (its shell compiler adds -fPIC -shared itself).
PEER_JIT_FLAGS = tuple(f for f in DEFAULT_FLAGS if f not in ("-std=c99", "-fPIC", "-shared"))
#: Names of the functions in the scipy peers' shared library.
ODE_NAME, ODE_JAC_NAME = "peer_ode", "peer_ode_jac"


@dataclass(frozen=True)
class Segment:
    """One input-continuous stretch ``[t0, t1]`` of the run.

    Attributes
    ----------
    t0, t1 : float
        Bounds [s].
    u : ndarray
        Driver inputs held on the segment [V]: ``model.input_values`` at the midpoint.
    rows : ndarray of int
        Indices into the output grid of the times in ``(t0, t1]``.
    """

    t0: float
    t1: float
    u: np.ndarray
    rows: np.ndarray


@dataclass(frozen=True)
class Problem:
    """A simulation task shared by every method: parameters, start, segments, output grid."""

    p: np.ndarray
    x0: np.ndarray
    t_grid: np.ndarray
    segments: tuple

    @property
    def nx(self) -> int:
        return len(self.x0)


def make_problem(model, t_end: float, n_intervals: int) -> Problem:
    """The model's nominal run over ``[0, t_end]`` on ``n_intervals + 1`` equally spaced output
    times; every input breakpoint must be one of them (each segment then ends on the grid)."""
    t_grid = np.linspace(0.0, t_end, n_intervals + 1)
    bounds = [0.0, *model.breakpoints(t_end), t_end]
    segments = []
    for t0, t1 in zip(bounds[:-1], bounds[1:]):
        if not np.isclose(t_grid, t1, rtol=0, atol=1e-12).any():
            raise ValueError(f"breakpoint {t1} s is not on the output grid; choose n_intervals to match")
        rows = np.flatnonzero((t_grid > t0 + 1e-12) & (t_grid <= t1 + 1e-12))
        segments.append(Segment(t0, t1, model.input_values(0.5 * (t0 + t1)), rows))
    return Problem(model.parameter_vector(), model.default_x0(), t_grid, tuple(segments))


class CasadiForms:
    """The model's DAE and explicit ODE as CasADi SX, with ``pu = [p; u; t_shift]``.

    ``t_shift`` is the segment's start time: the integrators run each segment from their
    local time 0, and the model sees ``t + t_shift`` (so time-dependent models stay right).

    Parameters
    ----------
    model : emdyn.model.Model
    problem : Problem
    inputs : {"held", "signals"}
        ``held``: the driver inputs are the ``u`` of ``pu``, a segment's held value (or what a
        closed loop sets); ``signals``: the model's input signals as CasADi functions of
        ``t + t_shift`` (sines, tables, expressions exactly), for a problem of one segment
        (at a jump the right-continuous value would be used at a segment's end).
    """

    def __init__(self, model, problem: Problem, inputs: str = "held"):
        if inputs not in ("held", "signals"):
            raise ValueError(f"inputs must be 'held' or 'signals', got {inputs!r}")
        if inputs == "signals" and len(problem.segments) > 1:
            raise ValueError("inputs='signals' needs a problem of one input-continuous segment")
        nx, npar, nu = problem.nx, len(problem.p), len(problem.segments[0].u)
        self.t = ca.SX.sym("t")
        self.x = ca.SX.sym("x", nx)
        self.z = ca.SX.sym("z", nx)
        self.pu = ca.SX.sym("pu", npar + nu + 1)
        p, u, t_shift = self.pu[:npar], self.pu[npar:npar + nu], self.pu[npar + nu]
        if inputs == "signals":
            u = ca.vertcat(*[i.signal.casadi(self.t + t_shift) for i in model.inputs])
        started = time.perf_counter()
        self.residual = model.residual(self.t + t_shift, self.x, self.z, p, u)
        mass = ca.jacobian(self.residual, self.z)  # dF/dx': F is affine in x'
        if ca.depends_on(mass, self.z):
            raise ValueError("the residual is not affine in x'; the explicit ODE form does not apply")
        forcing = ca.substitute(self.residual, self.z, ca.DM.zeros(nx))
        self.ode = -ca.solve(mass, forcing)
        self.ode_jac = ca.jacobian(self.ode, self.x)
        #: Wall time to form the explicit ODE and its Jacobian symbolically [s].
        self.build_seconds = time.perf_counter() - started

    def parameters(self, problem: Problem, seg: Segment) -> np.ndarray:
        """The ``pu`` vector of one segment."""
        return np.concatenate([problem.p, seg.u, [seg.t0]])


def _relative_grid(problem: Problem, seg: Segment) -> np.ndarray:
    """Output times of a segment relative to its start, ending exactly at its end."""
    rel = problem.t_grid[seg.rows] - seg.t0
    rel[-1] = seg.t1 - seg.t0
    return rel


class SundialsRunner:
    """CasADi ``integrator`` with IDAS (semi-explicit DAE) or CVODES (explicit ODE).

    Parameters
    ----------
    forms : CasadiForms
    problem : Problem
    plugin : {"idas", "cvodes"}
    jit : bool
        Compile the integrator's functions to C (gcc) instead of the SX virtual machine.
    """

    def __init__(self, forms: CasadiForms, problem: Problem, plugin: str, jit: bool):
        self.forms, self.problem, self.plugin, self.jit = forms, problem, plugin, jit
        self.name = f"{'IDAS' if plugin == 'idas' else 'CVODES'} ({'jit C' if jit else 'SX VM'})"
        self._integrators = []
        self._counts = {}
        # IDAS's IDACalcIC starts from the consistent z = x' of each segment's start (the
        # explicit ODE there); from z = 0 its line search fails at rtol 1e-12
        self._consistent_z = ca.Function("consistent_z", [forms.t, forms.x, forms.pu], [forms.ode])

    def _dae(self) -> dict:
        f = self.forms
        if self.plugin == "idas":
            return {"t": f.t, "x": f.x, "z": f.z, "p": f.pu, "ode": f.z, "alg": f.residual}
        return {"t": f.t, "x": f.x, "p": f.pu, "ode": f.ode}

    def _options(self, rtol: float, atol: float) -> dict:
        opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 10**6}
        if self.plugin == "idas":
            # z = x' holds accelerations and current rates, algebraic in this form
            opts["suppress_algebraic"] = True
        if self.jit:
            opts.update(jit=True, compiler="shell",
                        jit_options={"compiler": "gcc", "flags": list(PEER_JIT_FLAGS)})
        return opts

    def prepare(self, rtol: float, atol: float) -> float:
        """Build one integrator per distinct segment grid; returns the build (jit compile)
        wall time [s]. Tolerances are construction options, so this runs per tolerance."""
        started = time.perf_counter()
        opts, dae, cache = self._options(rtol, atol), self._dae(), {}
        self._integrators = []
        for seg in self.problem.segments:
            rel = _relative_grid(self.problem, seg)
            key = tuple(np.round(rel, 12))
            if key not in cache:
                cache[key] = ca.integrator(f"{self.plugin}_{len(cache)}", self.plugin, dae, 0.0, rel, opts)
            self._integrators.append(cache[key])
        return time.perf_counter() - started

    def run(self, count: bool = False) -> np.ndarray:
        """States on the output grid (``len(t_grid) x nx``); ``count`` sums the solver
        statistics over the segments into :meth:`counts` (outside timed runs)."""
        prob = self.problem
        out = np.empty((len(prob.t_grid), prob.nx))
        out[0] = x = prob.x0
        totals = {"steps": 0, "f_evals": 0, "jac_evals": 0}
        for seg, integ in zip(prob.segments, self._integrators):
            args = {"x0": x, "p": self.forms.parameters(prob, seg)}
            if self.plugin == "idas":
                args["z0"] = self._consistent_z(0.0, x, args["p"])
            xf = np.array(integ(**args)["xf"])
            out[seg.rows] = xf.T
            x = xf[:, -1]
            if count:
                st = integ.stats()
                totals["steps"] += st["nsteps"]
                totals["f_evals"] += st["nfevals"]
                totals["jac_evals"] += st["n_call_jacF"]
        if count:
            self._counts = totals
        return out

    def counts(self) -> dict:
        return dict(self._counts)


class SemiExplicit:
    """``model.residual`` as CasADi's semi-explicit DAE: a component is differential when its
    x' enters F (structural nonzeros of dF/dx'), ``x_d' = z_d``; every other component
    (multipliers, mu, accelerations, dependent coordinates) is algebraic with z_d;
    ``0 = F(t, [x_d, x_a], [z_d, 0])``.

    Parameters
    ----------
    model : emdyn.model.Model
    inputs : {"held", "signals"}
        As :class:`CasadiForms`: ``u`` a parameter, or the input signals of ``t``.

    Attributes
    ----------
    diff, alg : ndarray of int
        Indices into emdyn's x of the differential and the algebraic components.
    dae : dict
        The integrator's ``t, x, z, p, ode, alg``; ``p = [model parameters; u]``.
    """

    def __init__(self, model, inputs: str = "held"):
        if inputs not in ("held", "signals"):
            raise ValueError(f"inputs must be 'held' or 'signals', got {inputs!r}")
        nx = len(model.states)
        t = ca.SX.sym("t")
        p, u = ca.SX.sym("p", len(model.parameters)), ca.SX.sym("u", len(model.inputs))
        u_model = ca.vertcat(*[i.signal.casadi(t) for i in model.inputs]) if inputs == "signals" else u
        sx, sxd = ca.SX.sym("x", nx), ca.SX.sym("xd", nx)
        pattern = ca.jacobian(model.residual(t, sx, sxd, p, u_model), sxd).sparsity()
        colind = pattern.colind()
        has = np.array([colind[k + 1] > colind[k] for k in range(nx)])
        self.diff, self.alg = np.flatnonzero(has), np.flatnonzero(~has)
        xd_, zd_, xa_ = (ca.SX.sym(n, len(i)) for n, i in (("xd", self.diff), ("zd", self.diff), ("xa", self.alg)))
        x_full, xd_full = ca.SX.zeros(nx), ca.SX.zeros(nx)
        for k, i in enumerate(self.diff):
            x_full[int(i)], xd_full[int(i)] = xd_[k], zd_[k]
        for k, i in enumerate(self.alg):
            x_full[int(i)] = xa_[k]
        self.dae = {"t": t, "x": xd_, "z": ca.vertcat(zd_, xa_), "p": ca.vertcat(p, u), "ode": zd_,
                    "alg": model.residual(t, x_full, xd_full, p, u_model)}
        self.nx = nx

    def state_names(self, model) -> tuple:
        return tuple(model.state_names[i] for i in self.diff), tuple(model.state_names[i] for i in self.alg)


class SemiExplicitIdas:
    """CasADi IDAS on a :class:`SemiExplicit` form over one input-continuous run from t = 0,
    started from emdyn's consistent ``model.initial_state()`` (``calc_ic`` off), the algebraic
    components out of the error test (``suppress_algebraic``).

    ``alg_atol_factors``: factors on atol for the algebraic components, tried in turn until
    IDAS gets through (an index-2 form such as GGL needs more than 1: its Newton test weighs
    the multipliers with the positions' atol); the one used is in :attr:`note`.
    """

    def __init__(self, name: str, model, forms: SemiExplicit, grid, jit: bool = False, alg_atol_factors=(1.0,)):
        self.name, self.model, self.forms, self.grid, self.jit = name, model, forms, np.asarray(grid), jit
        self.factors = tuple(alg_atol_factors)
        self.x0, self.xd0 = model.initial_state()
        self.pu = np.concatenate([model.parameter_vector(), model.input_values(0.0)])
        self._integ = None
        self._counts: dict = {}
        self.note = ""

    def _options(self, rtol: float, atol: float, factor: float) -> dict:
        nd, nz = len(self.forms.diff), len(self.forms.diff) + len(self.forms.alg)
        opts = {"reltol": rtol, "abstol": atol, "max_num_steps": 10**7, "suppress_algebraic": True,
                "calc_ic": False, "init_xdot": [float(v) for v in self.xd0[self.forms.diff]],
                "abstolv": [atol] * nd + [atol * factor] * nz}
        if self.jit:
            opts.update(jit=True, compiler="shell", jit_options={"compiler": "gcc", "flags": list(PEER_JIT_FLAGS)})
        return opts

    def _args(self) -> dict:
        d, a = self.forms.diff, self.forms.alg
        return {"x0": self.x0[d], "z0": np.concatenate([self.xd0[d], self.x0[a]]), "p": self.pu}

    def prepare(self, rtol: float, atol: float) -> float:
        started = time.perf_counter()
        self._integ = None
        for factor in self.factors:
            integ = ca.integrator("idas_semi", "idas", self.forms.dae, 0.0, self.grid[1:],
                                  self._options(rtol, atol, factor))
            try:
                integ(**self._args())
            except RuntimeError:
                continue
            self._integ = integ
            self.note = "" if factor == 1.0 else f"algebraic atol x{factor:.0e}"
            return time.perf_counter() - started
        raise RuntimeError(f"IDAS failed at rtol {rtol:g} with every algebraic atol factor {self.factors}")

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


def compile_ode_library(forms: CasadiForms, directory) -> tuple[dict, float]:
    """CasADi codegen + gcc of the explicit ODE and its Jacobian; loaded by ``casadi.external``.

    Returns
    -------
    functions : dict
        ``{"ode": Function (x, pu) -> x', "jac": Function (x, pu) -> dx'/dx (dense)}``
    seconds : float
        Wall time of codegen + compile [s].
    """
    started = time.perf_counter()
    directory = Path(directory)
    f = forms
    ode = ca.Function(ODE_NAME, [f.x, f.pu], [f.ode])
    jac = ca.Function(ODE_JAC_NAME, [f.x, f.pu], [ca.densify(f.ode_jac)])
    gen = ca.CodeGenerator("peer_ode.c", {"with_header": False})
    gen.add(ode)
    gen.add(jac)
    gen.generate(str(directory) + "/")
    lib = directory / "libpeer_ode.so"
    subprocess.run(["gcc", *PEER_C_FLAGS, str(directory / "peer_ode.c"), "-o", str(lib), "-lm"], check=True)
    functions = {"ode": ca.external(ODE_NAME, str(lib)), "jac": ca.external(ODE_JAC_NAME, str(lib))}
    return functions, time.perf_counter() - started


class ScipyRunner:
    """``scipy.integrate.solve_ivp`` (BDF or Radau) on the compiled explicit ODE with its
    exact Jacobian; ``pu`` is converted to a CasADi DM once per segment, not per call."""

    def __init__(self, functions: dict, forms: CasadiForms, problem: Problem, method: str):
        self.functions, self.forms, self.problem, self.method = functions, forms, problem, method
        self.name = f"scipy {method} (C via external)"
        self.rtol = self.atol = None
        self._counts = {}

    def prepare(self, rtol: float, atol: float) -> float:
        self.rtol, self.atol = rtol, atol
        return 0.0

    def run(self, count: bool = False) -> np.ndarray:
        prob = self.problem
        ode, jac = self.functions["ode"], self.functions["jac"]
        out = np.empty((len(prob.t_grid), prob.nx))
        out[0] = x = prob.x0
        totals = {"steps": 0, "f_evals": 0, "jac_evals": 0}
        for seg in prob.segments:
            pu = ca.DM(self.forms.parameters(prob, seg))
            t_eval = prob.t_grid[seg.rows].copy()
            t_eval[-1] = seg.t1
            sol = solve_ivp(lambda t, y, pu=pu: ode(y, pu).full().ravel(), (0.0, seg.t1 - seg.t0), x,
                            method=self.method, t_eval=t_eval - seg.t0, rtol=self.rtol, atol=self.atol,
                            jac=lambda t, y, pu=pu: jac(y, pu).full(), dense_output=count)
            if sol.status != 0:
                raise RuntimeError(f"{self.name} failed at rtol {self.rtol}: {sol.message}")
            out[seg.rows] = sol.y.T
            x = sol.y[:, -1]
            if count:
                totals["steps"] += len(sol.sol.ts) - 1
                totals["f_evals"] += sol.nfev
                totals["jac_evals"] += sol.njev
        if count:
            self._counts = totals
        return out

    def counts(self) -> dict:
        return dict(self._counts)


def scratch_dir() -> tempfile.TemporaryDirectory:
    """A temporary folder for generated peer code."""
    return tempfile.TemporaryDirectory(prefix="emdyn-bench-peers-")
