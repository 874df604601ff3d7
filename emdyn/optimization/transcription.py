"""Direct collocation of a task: Radau IIA of degree d on the model's implicit residual.

Why direct collocation on ``F(t, x, x', p, u) = 0`` (and not multiple shooting):

- The residual is the very function the C integrator solves (seed Eq. 20), used as is:
  at each collocation point ``x'`` is the derivative of the interval's polynomial, so the
  mass matrix is never inverted and the Newton structure of the model carries over.
- The current loop of a current-feedback driver has a time constant
  ``La / (Ra + (1 + A) R1)`` ~ 15 us, against motions of seconds. No practical grid
  resolves it. Radau IIA is stiffly accurate and L-stable (its stability function
  vanishes at infinity), so on such a grid the fast current collocates onto its slow
  manifold -- the quasi-steady current ``I ~ (A V_in - Ka N q') / (Ra + (1 + A) R1)`` --
  while the mechanics keep the scheme's full order. This is the quasi-steady treatment,
  obtained from the unchanged model rather than a reduced copy. The true current
  differs by a boundary layer of a few time constants after each input kink (piecewise
  linear) or jump (piecewise constant); its effect on the motion is the layer's charge,
  ~ dI * tau, i.e. micro-radians (the verification measures it). If the driver
  saturates, the loop opens and the armature's own ``La / (Ra + R1)`` ~ 1.4 ms takes
  over; the grid resolves that only partly, which shows in the verification error of
  problems that ride the bus limit (minimum time).
- Sparse, exact derivatives: the per-interval function is CasADi SX, mapped over the
  intervals, so IPOPT gets the exact Hessian of the Lagrangian at modest cost.

Layout of the decision vector ``w``::

    [x(0) (nx) | x at the d collocation points of every interval (nx * d * N) |
     free inputs at their nodes (n_free * n_nodes) | T (free horizon only)]

Radau's last point is the interval's end, so interval k+1 starts at interval k's last
point: continuity holds by construction. Inputs are piecewise linear (nodes at the
interval boundaries, continuous) or piecewise constant (one value per interval).

Closed kinematic loops need no extra path constraints: a loop model's residual holds its
closure rows ``Phi(q) = 0`` and ``J_c v = 0`` (:mod:`emdyn.mechanics.closure`), so
collocating ``F`` imposes them at every collocation point with the rest of the dynamics.
:func:`model_invariants` is where invariants that the residual lacks would enter as
equality path constraints; it returns none.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class RadauScheme:
    """Radau IIA collocation of degree ``d`` on the unit interval.

    Attributes
    ----------
    degree : int
    points : ndarray (d,)
        Collocation points ``c_j`` in (0, 1], the last equal to 1.
    derivative : ndarray (d+1, d)
        ``x'(c_j) = sum_r x_r derivative[r, j] / h`` with ``x_0`` the interval start.
    weights : ndarray (d,)
        Quadrature ``int_0^1 f = sum_j weights[j] f(c_j)`` (the Butcher tableau's b;
        exact for polynomials of degree 2d - 2).
    """

    degree: int
    points: np.ndarray
    derivative: np.ndarray
    weights: np.ndarray


def radau_scheme(degree: int) -> RadauScheme:
    """Points, differentiation matrix and weights of Radau IIA collocation."""
    c = np.array(ca.collocation_points(degree, "radau"), dtype=float)
    nodes = np.concatenate([[0.0], c])
    deriv = np.zeros((degree + 1, degree))
    for r in range(degree + 1):
        basis = np.poly1d([1.0])
        for s in range(degree + 1):
            if s != r:
                basis *= np.poly1d([1.0, -nodes[s]]) / (nodes[r] - nodes[s])
        deriv[r] = np.polyder(basis)(c)
    weights = np.zeros(degree)
    for j in range(degree):
        basis = np.poly1d([1.0])
        for s in range(degree):
            if s != j:
                basis *= np.poly1d([1.0, -c[s]]) / (c[j] - c[s])
        antider = np.polyint(basis)
        weights[j] = antider(1.0) - antider(0.0)
    return RadauScheme(degree, c, deriv, weights)


def model_invariants(model, x):
    """Invariants at state ``x`` (SX column) imposed as equality path constraints at
    every collocation point, beyond the residual.

    None: a loop's position and velocity constraints are rows of the residual itself
    (see the module docstring), which collocation already imposes at every point.
    """
    return ca.SX(0, 1)


@dataclass(frozen=True)
class PathLimit:
    """``|output| <= limit`` at every collocation point, for the output named ``name``."""

    name: str
    index: int
    limit: float


class Collocation:
    """The NLP of one task: variables, bounds, constraints and objective.

    Parameters
    ----------
    task : emdyn.optimization.task.Task
    params : ndarray
        Numeric parameter vector of the model.
    fractions : array, optional
        Interval boundaries as fractions of T, from 0 to 1 (default: ``task.intervals``
        equal intervals); :func:`refine_grid` makes non-uniform ones.
    """

    def __init__(self, task, params, fractions=None):
        self.task = task
        self.model = model = task.model
        self.p = np.asarray(params, dtype=float)
        self.scheme = radau_scheme(task.degree)
        if fractions is None:
            fractions = np.linspace(0.0, 1.0, task.intervals + 1)
        self.fractions = np.asarray(fractions, dtype=float)
        self.N = len(self.fractions) - 1
        self.nx = len(model.states)
        motors = [m.name for m in model.spec.motors]
        self.motor_names = motors
        self.free = [motors.index(m) for m in task.free_inputs]
        self.fixed = [i for i in range(len(motors)) if i not in self.free]
        self.nf = len(self.free)
        self.linear = task.parameterization == "piecewise_linear"
        self.n_nodes = self.N + 1 if self.linear else self.N
        self.free_T = task.horizon.free
        self.path_limits = self._path_limits()
        self._build()

    # -- layout ------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return self.N * self.scheme.degree

    @cached_property
    def slices(self) -> dict:
        nx, d, N = self.nx, self.scheme.degree, self.N
        a = nx
        b = a + nx * d * N
        c = b + self.nf * self.n_nodes
        return {"x0": slice(0, a), "xc": slice(a, b), "u": slice(b, c), "T": slice(c, c + int(self.free_T))}

    @property
    def n_w(self) -> int:
        return self.slices["T"].stop

    def unit_times(self) -> np.ndarray:
        """All state times (0 then every collocation point) as fractions of T."""
        f, c = self.fractions, self.scheme.points
        return np.concatenate([[0.0], (f[:-1, None] + np.diff(f)[:, None] * c[None, :]).ravel()])

    def input_unit_times(self) -> np.ndarray:
        """Times of the input nodes as fractions of T (interval starts for piecewise constant)."""
        return self.fractions[:self.n_nodes].copy()

    def _path_limits(self):
        model, b = self.model, self.task.bounds
        out = []
        for kind, limits in (("v", b.terminal_voltage), ("amplifier", b.amplifier)):
            for m in self.motor_names:
                if limits.get(m) is not None:
                    name = f"{m}.{kind}"
                    out.append(PathLimit(name, model.output_names.index(name), float(limits[m])))
        return tuple(out)

    # -- symbolic interval ---------------------------------------------------------
    def _interval_function(self):
        """SX function of one interval: residuals, path outputs, objective integrand, x'."""
        model, sch = self.model, self.scheme
        nx, d, nu = self.nx, sch.degree, len(self.motor_names)
        xs = ca.SX.sym("xs", nx)
        xc = ca.SX.sym("xc", nx, d)
        ua = ca.SX.sym("ua", self.nf)
        ub = ca.SX.sym("ub", self.nf)
        t0 = ca.SX.sym("t0")
        h = ca.SX.sym("h")
        p = ca.SX.sym("p", len(self.p))
        X = ca.horzcat(xs, xc)
        signals = [i.signal for i in model.inputs]
        res, path, integrand, xds = [], [], [], []
        for j in range(d):
            cj = float(sch.points[j])
            t = t0 + cj * h
            xd = ca.mtimes(X, ca.DM(sch.derivative[:, j])) / h
            u_free = (1 - cj) * ua + cj * ub if self.linear else ua
            u = [None] * nu
            for k, i in enumerate(self.free):
                u[i] = u_free[k]
            for i in self.fixed:
                u[i] = signals[i].casadi(t)
            u = ca.vertcat(*u)
            x = xc[:, j]
            res.append(model.residual(t, x, xd, p, u))
            y = model.outputs(t, x, xd, p, u)
            path.append(ca.vertcat(*[y[pl.index] for pl in self.path_limits], model_invariants(model, x)))
            integrand.append(self._integrand(t, y, u))
            xds.append(xd)
        cost = h * sum(float(w) * L for w, L in zip(sch.weights, integrand))
        return ca.Function("interval", [xs, xc, ua, ub, t0, h, p],
                           [ca.vertcat(*res), ca.horzcat(*path), cost, ca.horzcat(*xds)],
                           ["xs", "xc", "ua", "ub", "t0", "h", "p"], ["F", "path", "cost", "xd"])

    def _integrand(self, t, y, u):
        names = self.model.output_names
        L = 0
        for term in self.task.objective:
            if term.kind == "resistive_energy":
                L += term.weight * sum(y[names.index(f"{m}.loss_resistive")] for m in self.motor_names)
            elif term.kind == "input_effort":
                L += term.weight * sum(u[i] ** 2 for i in self.free)
            elif term.kind == "tracking":
                L += term.weight * sum((y[names.index(n)] - ref.casadi(t)) ** 2 for n, ref in term.signals)
        return L

    def _start_on_manifold(self, x0, u0_free, p):
        """The free motors' circuit rows at t = 0 with ``I'(0) = 0`` (piecewise-linear
        inputs only).

        The spec starts with given currents (zero); a first input node off the current
        loop's equilibrium would make the true current jump within ~15 us -- a terminal
        voltage spike of ``A * V_in(0)`` no collocation grid sees. Requiring the start to
        be a steady state of the circuit removes that boundary layer, so the re-simulated
        voltages match the optimizer's. (Piecewise-constant inputs jump at every node
        anyway; there the spikes are physical and the verification reports them.)
        """
        model = self.model
        # the free motors' circuits only: a motor that keeps its spec input has a fixed
        # V_in(0), which no free input can balance (its row would be a nonzero constant,
        # and the task "infeasible"); its current transient at t = 0 is the spec's
        currents = {s.name: k for k, s in enumerate(model.states) if s.kind == "i" and not s.algebraic}
        rows = [currents[f"{self.motor_names[i]}.i"] for i in self.free if f"{self.motor_names[i]}.i" in currents]
        if not self.linear or not rows:
            return ca.MX(0, 1)
        u = [None] * len(self.motor_names)
        for k, i in enumerate(self.free):
            u[i] = u0_free[k]
        for i in self.fixed:
            u[i] = float(model.inputs[i].signal.value(0.0))
        F0 = model.residual(0.0, x0, ca.DM.zeros(self.nx), p, ca.vertcat(*u))
        return F0[rows]

    def _terminal_cost(self, xT, T, p):
        """Mayer terms: final time and residual vibration energy at T."""
        model = self.model
        J = 0
        for term in self.task.objective:
            if term.kind == "final_time":
                J += term.weight * T
            elif term.kind == "residual_vibration":
                J += term.weight * vibration_energy(model, xT, p, term.elements)
        return J

    # -- the NLP ---------------------------------------------------------------------
    def _build(self):
        nx, d, N, sl = self.nx, self.scheme.degree, self.N, self.slices
        w = ca.MX.sym("w", self.n_w)
        p = ca.MX.sym("p", len(self.p))  # an NLP parameter: continuation re-solves, no rebuild
        x0 = w[sl["x0"]]
        Xc = ca.reshape(w[sl["xc"]], nx, d * N)
        U = ca.reshape(w[sl["u"]], self.nf, self.n_nodes)
        T = w[sl["T"]] if self.free_T else self.task.horizon.T
        frac = ca.DM(self.fractions)
        h = T * ca.diff(frac).T
        starts = ca.horzcat(x0, Xc[:, d - 1:d * (N - 1):d]) if N > 1 else x0
        ua = U[:, 0:N]
        ub = U[:, 1:N + 1] if self.linear else U
        t0 = T * frac[:-1].T
        fn = self._interval_function()
        self.interval = fn
        mapped = fn.map(N, "serial")
        F, path, cost, xd = mapped(starts, Xc, ua, ub, t0, h, p)
        self.n_path = path.shape[0]
        J = ca.sum2(cost) + self._terminal_cost(Xc[:, d * N - 1], T, p)
        start = self._start_on_manifold(x0, U[:, 0], p)
        self.n_start = start.numel()
        # qd: hold -- x'(T) = 0 on the differential states (the last collocation point is T)
        hold = xd[[k for k, s in enumerate(self.model.states) if not s.algebraic], -1] if self.task.final_hold \
            else ca.MX(0, 1)
        self.n_hold = hold.numel()
        g = ca.vertcat(ca.vec(F), ca.vec(path), start, hold)
        self.nlp = {"x": w, "p": p, "f": J, "g": g}
        self.n_residual = F.numel()
        self._xd_fn = ca.Function("xd_all", [w, p], [xd])
        self._g_fn = ca.Function("g", [w, p], [g])
        self._f_fn = ca.Function("f", [w, p], [J])

    def bounds(self, margins=None):
        """``(lbx, ubx, lbg, ubg)``: initial and final conditions, state and input limits.

        ``margins``: ``{signal: factor}`` scales the limit of a motor current (``m1.i``)
        or path output (``m1.amplifier``, ``m1.v``) by ``factor`` <= 1 (the back-off of
        :func:`emdyn.optimization.solve.optimize`).
        """
        margins = margins or {}
        if any(not 0.0 < f <= 1.0 for f in margins.values()):
            raise ValueError(f"limit margins must lie in (0, 1], got {margins}")
        task, model, nx, d, N, sl = self.task, self.model, self.nx, self.scheme.degree, self.N, self.slices
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        # x(0) from the spec, except algebraic currents (La = 0), which follow their equation
        x0 = model.default_x0()  # the spec's q0, qd0 and zero currents
        for i, s in enumerate(model.states):
            if not s.algebraic:
                lbx[i] = ubx[i] = x0[i]
        lo_state = np.full(nx, -np.inf)
        hi_state = np.full(nx, np.inf)
        names = model.state_names
        for m in self.motor_names:
            lim = task.bounds.current.get(m)
            if lim is not None and f"{m}.i" in names:
                k = names.index(f"{m}.i")
                lim = lim * margins.get(f"{m}.i", 1.0)
                lo_state[k], hi_state[k] = -lim, lim
        for j, (lo, hi) in task.bounds.joints.items():
            k = names.index(f"{j}.q")
            lo_state[k], hi_state[k] = lo, hi
        xc = sl["xc"]
        lbx[xc] = np.tile(lo_state, d * N)
        ubx[xc] = np.tile(hi_state, d * N)
        last = xc.stop - nx
        for j, val in task.final_q.items():
            k = names.index(f"{j}.q")
            lbx[last + k] = ubx[last + k] = val
        for j, val in task.final_qd.items():
            k = names.index(f"{j}.qd")
            lbx[last + k] = ubx[last + k] = val
        vin = np.array([task.bounds.vin[self.motor_names[i]] or np.inf for i in self.free])
        lbx[sl["u"]] = np.tile(-vin, self.n_nodes)
        ubx[sl["u"]] = np.tile(vin, self.n_nodes)
        last_u = sl["u"].stop - self.nf  # the last node's inputs (column-major layout)
        for k, i in enumerate(self.free):
            val = task.final_vin.get(self.motor_names[i])
            if val is not None:
                lbx[last_u + k] = ubx[last_u + k] = val
        if self.free_T:
            lbx[sl["T"]] = task.horizon.lower
            ubx[sl["T"]] = task.horizon.upper
        lim = np.array([pl.limit * margins.get(pl.name, 1.0) for pl in self.path_limits]
                       + [0.0] * (self.n_path - len(self.path_limits)))
        is_eq = np.arange(self.n_path) >= len(self.path_limits)  # model_invariants rows: = 0
        lo_p = np.where(is_eq, 0.0, -lim)
        rest = np.zeros(self.n_start + self.n_hold)
        lbg = np.concatenate([np.zeros(self.n_residual), np.tile(lo_p, self.n_points), rest])
        ubg = np.concatenate([np.zeros(self.n_residual), np.tile(lim, self.n_points), rest])
        return lbx, ubx, lbg, ubg

    @property
    def n_constraints(self) -> int:
        """Rows of g: collocation residuals, path limits at every point, start rows, hold rows."""
        return self.n_residual + self.n_path * self.n_points + self.n_start + self.n_hold

    def adjustable_limits(self) -> tuple:
        """Signals whose limit :meth:`bounds` can tighten: bounded motor currents and path
        outputs."""
        names = self.model.state_names
        cur = [f"{m}.i" for m in self.motor_names
               if self.task.bounds.current.get(m) is not None and f"{m}.i" in names]
        return tuple(cur) + tuple(pl.name for pl in self.path_limits)

    # -- packing --------------------------------------------------------------------
    def pack(self, X, U, T):
        """Decision vector from states at :meth:`unit_times` (nx, 1 + N d), input nodes
        (n_free, n_nodes) and T."""
        w = np.zeros(self.n_w)
        sl = self.slices
        w[sl["x0"]] = X[:, 0]
        w[sl["xc"]] = X[:, 1:].ravel(order="F")
        w[sl["u"]] = np.asarray(U).ravel(order="F")
        if self.free_T:
            w[sl["T"]] = T
        return w

    def unpack(self, w):
        """``(T, X (nx, 1 + N d), Xd (nx, N d), U (n_free, n_nodes))`` of a decision vector."""
        w = np.asarray(w, dtype=float).ravel()
        sl = self.slices
        T = float(w[sl["T"]][0]) if self.free_T else float(self.task.horizon.T)
        X = np.column_stack([w[sl["x0"]], w[sl["xc"]].reshape(self.nx, -1, order="F")])
        U = w[sl["u"]].reshape(self.nf, self.n_nodes, order="F")
        Xd = np.array(self._xd_fn(w, self.p))
        return T, X, Xd, U

    def violation(self, w, p=None) -> float:
        """Largest violation of any constraint or bound at ``w`` (SI units of each row), for
        the parameters ``p`` (default the collocation's: a continuation stage solves with
        others)."""
        lbx, ubx, lbg, ubg = self.bounds()
        w = np.asarray(w, dtype=float).ravel()
        g = np.array(self._g_fn(w, self.p if p is None else p)).ravel()
        viol = [np.maximum(lbx - w, 0), np.maximum(w - ubx, 0), np.maximum(lbg - g, 0), np.maximum(g - ubg, 0)]
        return float(max(v.max(initial=0.0) for v in viol))

    def objective(self, w) -> float:
        return float(self._f_fn(np.asarray(w, dtype=float).ravel(), self.p))


#: An interval is split when the smoothed Coulomb friction ``tanh(N q' / w_s)`` of a
#: motor changes by more than this across its points: the sign change the grid smears.
FRICTION_SWING = 0.1
#: Parts each marked interval is split into per refinement pass.
SPLIT = 4


def refine_grid(col: Collocation, X, p) -> np.ndarray | None:
    """Finer interval fractions where a motor's friction switches, or None if none does.

    The spec's Coulomb friction turns over within ``|N q'| < w_s`` (1 rad/s motor side,
    i.e. 0.005 rad/s of joint speed through a 199:1 gear) -- far below what a uniform grid
    resolves -- at starts, stops and reversals. Uniform grids put their error there
    (benchmarks/README.md, "Design measurements: Friction grid refinement"). Those
    intervals are split into :data:`SPLIT` parts; the rest of the grid is kept.

    Parameters
    ----------
    X : ndarray (nx, 1 + N d)
        States at :meth:`Collocation.unit_times`.
    """
    model, d, N = col.model, col.scheme.degree, col.N
    names = model.parameters.names
    marked = np.zeros(N, dtype=bool)
    nq = model.tree.nq
    for m in model.spec.motors:
        tau_c = p[names.index(f"motors.{m.name}.static_friction")]
        lk = model.tree.link_of_joint(m.joint)
        if tau_c <= 0 or lk.nv == 0:
            continue
        gear = p[names.index(f"motors.{m.name}.gear")]
        w_s = p[names.index(f"motors.{m.name}.friction_smoothing")]
        f = np.tanh(gear * X[nq + lk.v_index] / w_s)
        for k in range(N):
            pts = f[k * d:(k + 1) * d + 1]  # interval start and its d points
            marked[k] |= pts.max() - pts.min() > FRICTION_SWING
    if not marked.any():
        return None
    fr = col.fractions
    out = [0.0]
    for k in range(N):
        parts = SPLIT if marked[k] else 1
        out += list(fr[k] + (fr[k + 1] - fr[k]) * np.arange(1, parts + 1) / parts)
    out[-1] = 1.0
    return np.array(out)


def interpolate_solution(old: Collocation, w, new: Collocation) -> np.ndarray:
    """Decision vector of ``new`` from ``old``'s solution: its collocation polynomials
    evaluated at the new points, its (piecewise-linear or constant) inputs at the new
    nodes -- both exact where the grids coincide."""
    T, X, _, U = old.unpack(w)
    d = old.scheme.degree
    nodes = np.concatenate([[0.0], old.scheme.points])
    fo = old.fractions
    tn = new.unit_times()
    Xn = np.zeros((old.nx, len(tn)))
    for i, tau in enumerate(tn):
        k = min(max(np.searchsorted(fo, tau, side="right") - 1, 0), old.N - 1)
        s = (tau - fo[k]) / (fo[k + 1] - fo[k])
        Xk = X[:, k * d:(k + 1) * d + 1]
        basis = np.array([np.prod([(s - nodes[q]) / (nodes[r] - nodes[q]) for q in range(d + 1) if q != r])
                          for r in range(d + 1)])
        Xn[:, i] = Xk @ basis
    un = new.input_unit_times()
    if old.linear:
        Un = np.array([np.interp(un, old.input_unit_times(), row) for row in U])
    else:
        idx = np.clip(np.searchsorted(old.input_unit_times(), un, side="right") - 1, 0, old.n_nodes - 1)
        Un = U[:, idx]
    return new.pack(Xn, Un.reshape(new.nf, new.n_nodes), T)


def vibration_energy(model, x, p, elements):
    """Energy left in the named spring elements' joints at state ``x`` (CasADi column).

    ``sum_e 1/2 k_e (q_e - rest_e)^2 + 1/2 M_ee(q) qd_e^2``: the elastic energy of each
    lumped-flexible joint plus its own kinetic energy, with ``M_ee = dF_e/dqdd_e`` the
    diagonal of the residual's mass matrix (reflected rotor inertia included). With the
    rigid joints at rest at T (rest-to-rest), this is the vibration energy that remains.
    ``p``: parameter vector (numeric or symbolic).
    """
    tree = model.tree
    nq, nx, npar = tree.nq, len(model.states), len(model.parameters.names)
    xs = ca.SX.sym("x", nx)
    xd = ca.SX.sym("xd", nx)
    ps = ca.SX.sym("p", npar)
    F = model.residual(0.0, xs, xd, ps, ca.DM.zeros(len(model.spec.motors)))
    names = model.parameters.names
    E = 0
    for e in elements:
        f = next(f for f in model.spec.force_elements if f.name == e)
        lk = tree.link_of_joint(f.joint)
        row = nq + lk.v_index
        k = ps[names.index(f"force_elements.{e}.stiffness")]
        rest = ps[names.index(f"force_elements.{e}.rest")]
        M_ee = ca.jacobian(F[row], xd[row])
        E += 0.5 * k * (xs[lk.q_index] - rest) ** 2 + 0.5 * M_ee * xs[row] ** 2
    return ca.Function("vibration_energy", [xs, ps], [E])(x, p)
