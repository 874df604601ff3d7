"""Built-in verification: re-simulate a plan's inputs with the C BDF integrator and compare.

The optimized V_in become table inputs (``linear`` for piecewise-linear plans, ``hold``
for piecewise-constant ones) -- exactly the functions the collocation used -- and the
spec's model is integrated by ``emdyn.compile(model).simulate(..., inputs=...)`` at tight
tolerances, output at every collocation point. The report gives the largest difference
per state kind (joint positions, rates, currents) and checks every bound on the
simulated trajectory, sampled far finer than the collocation grid.

The verdict (:attr:`Verification.ok`, and the exit status of ``emdyn optimize``) asks for
two things. The re-simulated joint positions stay within ``POSITION_TOLERANCE`` of the
optimizer's, and so within it of the final conditions. And every limit holds: at the
collocation points to IPOPT's tolerance, and between them, where collocation imposes nothing,
to ``BOUND_OVERSHOOT``. A ``qd: hold`` plan must also stay: simulated on past T with its last
input held, its joints move less than ``POSITION_TOLERANCE``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from emdyn.sim import compile

#: Re-simulation tolerances: well below the differences being measured.
VERIFY_RTOL = 1e-9
VERIFY_ATOL = 1e-11
#: Samples per collocation interval for the bound check of the simulation.
BOUND_SAMPLES_PER_INTERVAL = 20
#: Largest |q_optimizer - q_simulation| [rad or m] a verified plan may have: the
#: re-simulation then also meets the final positions to this.
POSITION_TOLERANCE = 1e-3
#: A ``qd: hold`` plan is also simulated on for this fraction of its horizon past T with the
#: last input held; its joints must stay within POSITION_TOLERANCE of their state at T.
HOLD_CHECK_FRACTION = 0.5
#: Relative slack of a limit at the collocation points, where the NLP imposes it
#: (IPOPT's constraint tolerance, relative).
BOUND_TOLERANCE = 1e-6
#: Relative overshoot of a limit allowed between collocation points, in the fine
#: re-simulation. Collocation imposes limits only at its points, and an active amplifier
#: limit is overshot by the current loop's lag until :func:`~emdyn.optimization.solve.optimize`
#: backs the limit off (benchmarks/README.md, "Design measurements: Limit back-off").
#: 0.2 % is below the precision of a datasheet limit (330 V given to 3 digits).
BOUND_OVERSHOOT = 2e-3


@dataclass(frozen=True)
class BoundCheck:
    """One limit over a trajectory: the largest ``|value|`` found and the limit."""

    name: str
    limit: float
    collocation_max: float
    simulation_max: float
    signal: str  # the limited signal (m1.amplifier, m1.i, j1.q...): what a back-off tightens

    @property
    def held_at_points(self) -> bool:
        """Held at the collocation points, where the NLP imposes it (to ``BOUND_TOLERANCE``)."""
        return self.collocation_max <= self.limit * (1 + BOUND_TOLERANCE)

    @property
    def ok(self) -> bool:
        """Held at the collocation points and in the simulation (to ``BOUND_OVERSHOOT``)."""
        return self.held_at_points and self.simulation_max <= self.limit * (1 + BOUND_OVERSHOOT)

    @property
    def overshoot(self) -> float:
        """Relative excess of the simulation over the limit (0 when within it)."""
        return max(0.0, self.simulation_max / self.limit - 1.0) if self.limit > 0 else 0.0

    def verdict(self) -> str:
        """``ok``, ``ok (+x % between collocation points ...)`` or why it is VIOLATED."""
        if not self.held_at_points:
            return "VIOLATED at the collocation points"
        if not self.ok:
            return f"VIOLATED between collocation points (+{self.overshoot:.2%}, over {BOUND_OVERSHOOT:.1%})"
        if self.overshoot > BOUND_TOLERANCE:
            return f"ok (+{self.overshoot:.2%} between collocation points, within {BOUND_OVERSHOOT:.1%})"
        return "ok"


@dataclass(frozen=True)
class Verification:
    """Optimizer vs C simulation of the same inputs.

    Attributes
    ----------
    plan : Plan
    result : emdyn.sim.Result
        The re-simulation at the plan's collocation times.
    fine : emdyn.sim.Result
        The re-simulation at ``BOUND_SAMPLES_PER_INTERVAL`` times per collocation
        interval (bound checks, plots).
    max_error : dict kind -> float
        Largest |optimizer - simulation| over all collocation points per state kind:
        ``q`` [rad or m], ``v`` [rad/s or m/s], ``i`` [A].
    final_error : dict kind -> float
        The same at T only.
    bounds : tuple of BoundCheck
    files : dict
        Written CSV files and spec snippet (when ``folder`` was given).
    hold_drift : float or None
        ``qd: hold`` plans: the largest joint motion [rad or m] in the HOLD_CHECK_FRACTION
        of the horizon after T, with the last input held; None for other plans.
    """

    plan: object
    result: object
    fine: object
    max_error: dict
    final_error: dict
    bounds: tuple
    files: dict = field(default_factory=dict)
    hold_drift: float | None = None

    @property
    def position_error(self) -> float:
        """Largest joint-position difference [rad or m], checked against :data:`POSITION_TOLERANCE`."""
        return self.max_error.get("q", 0.0)

    @property
    def bounds_ok(self) -> bool:
        return all(b.ok for b in self.bounds)

    @property
    def problems(self) -> tuple:
        """What fails the verification, one sentence each (empty: verified)."""
        out = []
        if not self.position_error <= POSITION_TOLERANCE:
            out.append(f"the re-simulated joint positions differ from the optimizer's by up to "
                       f"{self.position_error:.3g} rad or m (more than {POSITION_TOLERANCE:g}): refine the grid "
                       f"(`intervals`, `degree`)")
        out += [f"{b.name} {b.verdict()}: limit {b.limit:.6g}, simulation {b.simulation_max:.6g}"
                for b in self.bounds if not b.ok]
        if self.hold_drift is not None and not self.hold_drift <= POSITION_TOLERANCE:
            out.append(f"after T the held last input lets the joints move by {self.hold_drift:.3g} rad or m "
                       f"(more than {POSITION_TOLERANCE:g}): the final state is not static")
        return tuple(out)

    @property
    def ok(self) -> bool:
        """The plan holds in the C re-simulation (see the module's docstring)."""
        return not self.problems

    def __str__(self) -> str:
        units = {"q": "rad", "v": "rad/s", "i": "A"}
        lines = [f"verification of '{self.plan.task.name}' (C BDF, rtol {VERIFY_RTOL:g}):",
                 "  max |optimizer - simulation| over the collocation points: "
                 + ", ".join(f"{k} {v:.3g} {units.get(k, '')}" for k, v in self.max_error.items()),
                 "  at T: " + ", ".join(f"{k} {v:.3g} {units.get(k, '')}" for k, v in self.final_error.items())]
        for b in self.bounds:
            lines.append(f"  {b.name:<24} limit {b.limit:9.4g}   optimizer {b.collocation_max:9.4g}   "
                         f"simulation {b.simulation_max:9.4g}   {b.verdict()}")
        if self.hold_drift is not None:
            lines.append(f"  held after T for {HOLD_CHECK_FRACTION:g} T: joints move by {self.hold_drift:.3g} rad or m")
        problems = self.problems
        lines.append("  verified: " + ("yes" if not problems else "NO: " + "; ".join(problems)))
        return "\n".join(lines)


def verify(plan, *, folder=None, rtol=VERIFY_RTOL, atol=VERIFY_ATOL) -> Verification:
    """Re-simulate ``plan``'s inputs in C and compare with the optimizer's trajectory.

    Parameters
    ----------
    plan : Plan
    folder : path, optional
        Also write the inputs as CSV and a spec snippet there (:meth:`Plan.write_inputs`).
    """
    cached = getattr(plan, "_checked", None)
    if cached is not None and cached[:2] == (rtol, atol):  # already simulated (optimize's back-off)
        files = plan.write_inputs(folder) if folder is not None else {}
        return dataclasses.replace(cached[2], files=files)
    model = plan.model
    sim = compile(model)
    col = plan.collocation
    params = dict(zip(model.parameters.names, col.p))
    inputs = plan.input_signals()
    kw = {"rtol": rtol, "atol": atol, "params": params, "inputs": inputs}
    res = sim.simulate(plan.T, t_eval=plan.t, **kw)
    fine = sim.simulate(plan.T, t_eval=fine_times(col.fractions * plan.T), **kw)
    kinds = [s.kind for s in model.states]
    diff = np.abs(res.x - plan.x)
    # an algebraic current (La = 0) at t = 0 is the simulator's given x0, not a solution value
    diff[0, [k for k, s in enumerate(model.states) if s.algebraic]] = 0.0
    max_error, final_error = {}, {}
    for kind in ("q", "v", "i"):
        cols = [k for k, kd in enumerate(kinds) if kd == kind]
        if cols:
            max_error[kind] = float(diff[:, cols].max())
            final_error[kind] = float(diff[-1, cols].max())
    hold_drift = None
    if plan.task.final_hold:  # on past T, the inputs' tables holding their last node
        t_hold = plan.T * (1.0 + np.linspace(0.0, HOLD_CHECK_FRACTION, 101))
        held = sim.simulate(t_hold[-1], t_eval=np.concatenate([[0.0], t_hold]), **kw)
        q = held.x[1:][:, [k for k, kd in enumerate(kinds) if kd == "q"]]
        hold_drift = float(np.max(np.abs(q - q[0]))) if q.size else 0.0
    files = plan.write_inputs(folder) if folder is not None else {}
    ver = Verification(plan, res, fine, max_error, final_error, bound_checks(plan, fine), files, hold_drift)
    object.__setattr__(plan, "_checked", (rtol, atol, dataclasses.replace(ver, files={})))
    return ver


def fine_times(edges) -> np.ndarray:
    """``BOUND_SAMPLES_PER_INTERVAL`` samples in each collocation interval between
    ``edges`` [s], ends included: a refined grid's short intervals are sampled as finely
    as its long ones."""
    edges = np.asarray(edges, dtype=float)
    s = np.arange(BOUND_SAMPLES_PER_INTERVAL) / BOUND_SAMPLES_PER_INTERVAL
    inner = (edges[:-1, None] + s[None, :] * np.diff(edges)[:, None]).ravel()
    return np.append(inner, edges[-1])


def bound_checks(plan, fine) -> tuple:
    """Every limit of the task on the optimizer's points and on the fine re-simulation."""
    task, model = plan.task, plan.model
    checks = []

    def add(name, signal, limit, sim_values=None, lower=None):
        col_vals = plan[signal]  # a state over all points, or an output over the collocation points
        sim_vals = fine[signal] if sim_values is None else sim_values
        if lower is None:
            checks.append(BoundCheck(name, float(limit), float(np.max(np.abs(col_vals))),
                                     float(np.max(np.abs(sim_vals))), signal))
        else:  # an interval [lower, limit]: report the distance outside, as a limit of 0 excess
            mid, half = 0.5 * (lower + limit), 0.5 * (limit - lower)
            checks.append(BoundCheck(name, half, float(np.max(np.abs(col_vals - mid))),
                                     float(np.max(np.abs(sim_vals - mid))), signal))

    for m in model.spec.motors:
        b = task.bounds
        if m.name in task.free_inputs and b.vin.get(m.name) is not None:
            checks.append(BoundCheck(f"|{m.name}.vin| [V]", b.vin[m.name],
                                     float(np.max(np.abs(plan.inputs[m.name]))),
                                     float(np.max(np.abs(fine[f"{m.name}.vin"]))), f"{m.name}.vin"))
        if b.terminal_voltage.get(m.name) is not None:
            add(f"|{m.name}.v| [V]", f"{m.name}.v", b.terminal_voltage[m.name])
        if b.current.get(m.name) is not None and f"{m.name}.i" in model.state_names:
            add(f"|{m.name}.i| [A]", f"{m.name}.i", b.current[m.name])
        if b.amplifier.get(m.name) is not None:
            add(f"|{m.name}.amplifier| [V]", f"{m.name}.amplifier", b.amplifier[m.name])
    for j, (lo, hi) in task.bounds.joints.items():
        add(f"{j}.q range (half width)", f"{j}.q", hi, lower=lo)
    return tuple(checks)
