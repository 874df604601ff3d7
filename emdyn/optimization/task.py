"""An optimal-input task file (``format: emdyn-task/1``) -> frozen, SI-resolved :class:`Task`.

A task names a model spec and says what its motors should do::

    format: emdyn-task/1
    name: robot3_rest_to_rest          # optional; default: the file name
    spec: robot3.yaml                  # model spec, relative to this file
    optimize:
      horizon: 1.5 s                   # fixed T, or {free: true, guess: 1 s, min: 0.1 s, max: 5 s}
      intervals: 60                    # collocation intervals (default 50)
      degree: 3                        # Radau IIA collocation degree (default 3)
      free_inputs: [m1, m2, m3]        # motors whose V_in is designed (default: all);
                                       # the others keep their spec inputs
      parameterization: piecewise_linear   # or piecewise_constant (default piecewise_linear)
      bounds:
        vin: 322 V                     # |V_in|; default: R1*I_peak (current feedback, the input
                                       # that commands the peak current by seed Eq. 24), the
                                       # bus voltage for a voltage driver
        terminal_voltage: bus          # |m.v| <= bus voltage (default); a voltage; or none
        current: peak                  # |m.i| <= peak current (default); a current; or none
                                       # (no current or amplifier bound in mode ideal)
        amplifier: none                # |m.amplifier| (driver output) limit; default none
        joints: {j1: [-170 deg, 170 deg]}   # joint ranges (default: the spec's limits, else unbounded)
      final:                           # boundary conditions at T (initial state: the spec's)
        q: {j1: 60 deg}
        qd: rest                       # all joint rates zero at T, or {j1: 0, ...}; only at T:
                                       # after it the inputs hold their last node, which
                                       # need not hold the arm against gravity; or
                                       # hold: rest and x'(T) = 0, a static state the
                                       # last input holds after T
        vin: {m1: 0 V}                 # free inputs' last node, e.g. 0 V: the input
                                       # returns to zero at T without a jump after it
      objective:                       # weighted sum of named terms, each SI-valued
        resistive_energy: 1            # integral of sum_m Ra I_m^2 dt [J], all motors
        input_effort: 1e-6             # integral of sum_free V_in^2 dt [V^2 s]
        tracking: {weight: 1, signals: {j1.q: "0.5*t", tip.y: {times: [0, 1], values: [0, 0.1]}}}
        final_time: 1                  # T [s] (free horizon)
        residual_vibration: {weight: 1, elements: [spring1]}
      solver: {max_iter: 3000, tol: 1e-6, hessian: exact, print_level: 0,
               warm_start: simulation, continuation: friction, refine: 3, expand: true}
                                       # expand: one SX graph of the whole NLP (faster
                                       # iterations; false for large models, whose
                                       # expanded Hessian is slow to build and big)

Scalar bounds apply to every motor; a mapping ``{m1: 100 V, m2: 50 V}`` sets them per motor.
Every problem is collected with file, line and field, names get nearest-name suggestions,
and all are raised together as one :class:`~emdyn.errors.SpecError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emdyn.electrical import signals as sig
from emdyn.errors import ExpressionError, SpecError
from emdyn.model import load
from emdyn.spec import units as U
from emdyn.spec.loader import FORMAT as SPEC_FORMAT  # the loader and this module tell tasks from specs
from emdyn.spec.loader import TASK_FORMAT as FORMAT
from emdyn.spec.reader import MISSING, Reader, field_name, suggestion
from emdyn.spec.schema import SpringDamper
from emdyn.spec.yaml_source import load_document

TOP_KEYS = ("format", "name", "description", "spec", "optimize")
OPTIMIZE_KEYS = ("horizon", "intervals", "degree", "free_inputs", "parameterization", "bounds", "final",
                 "objective", "solver")
BOUND_KEYS = ("vin", "terminal_voltage", "current", "amplifier", "joints")
HORIZON_KEYS = ("free", "guess", "min", "max")
SOLVER_KEYS = ("max_iter", "tol", "hessian", "print_level", "warm_start", "continuation", "refine", "expand")
#: Grid refinement passes at friction sign changes (see transcription.refine_grid).
DEFAULT_REFINE = 3
CONTINUATIONS = ("friction", "none")
PARAMETERIZATIONS = ("piecewise_linear", "piecewise_constant")
HESSIANS = ("exact", "limited-memory")
WARM_STARTS = ("simulation", "none")
#: Objective terms and the fields each takes besides ``weight``.
TERMS = {
    "resistive_energy": (),
    "input_effort": (),
    "tracking": ("signals",),
    "final_time": (),
    "residual_vibration": ("elements",),
}
DEFAULT_INTERVALS = 50
DEFAULT_DEGREE = 3
MAX_DEGREE = 9
DEFAULT_MAX_ITER = 3000
#: IPOPT's tolerance on the scaled NLP error; objectives are O(1) J, residuals O(1) SI.
DEFAULT_TOL = 1e-6
#: Times at which a tracking reference is checked to be finite, over the (largest) horizon.
REFERENCE_SAMPLES = 2001
#: Free horizon without explicit limits: [guess / FREE_T_RANGE, guess * FREE_T_RANGE].
FREE_T_RANGE = 20.0


@dataclass(frozen=True)
class Horizon:
    """Final time T [s]: fixed (``free`` False, ``T``) or a decision variable in [lower, upper]."""

    T: float
    free: bool = False
    lower: float = 0.0
    upper: float = 0.0


@dataclass(frozen=True)
class Bounds:
    """Limits per motor (``None``: unbounded) and joint ranges [SI].

    Attributes
    ----------
    vin, terminal_voltage, current, amplifier : dict motor -> float or None
        Symmetric limits on |V_in|, |m.v|, |m.i|, |m.amplifier| [V, V, A, V].
    joints : dict joint -> (lower, upper)
        Joint position ranges [rad or m].
    """

    vin: dict
    terminal_voltage: dict
    current: dict
    amplifier: dict
    joints: dict


@dataclass(frozen=True)
class Term:
    """One objective term: ``kind`` (a key of :data:`TERMS`), ``weight`` and its options.

    ``signals``: tuple of (output name, reference Signal) for tracking; ``elements``: spring
    element names for residual vibration.
    """

    kind: str
    weight: float
    signals: tuple = ()
    elements: tuple = ()


@dataclass(frozen=True)
class SolverOptions:
    max_iter: int = DEFAULT_MAX_ITER
    tol: float = DEFAULT_TOL
    hessian: str = "exact"
    print_level: int = 0
    warm_start: str = "simulation"
    continuation: str = "friction"
    refine: int = DEFAULT_REFINE
    expand: bool = True


@dataclass(frozen=True)
class Task:
    """A validated optimal-input problem.

    Attributes
    ----------
    file, name : str
    spec_path : Path
        The model spec, resolved against the task file's folder.
    model : emdyn.model.Model
        The spec's model (built once while validating names).
    horizon : Horizon
    intervals, degree : int
    free_inputs : tuple of str
        Motor names whose V_in is designed.
    parameterization : {"piecewise_linear", "piecewise_constant"}
    bounds : Bounds
    final_q, final_qd : dict joint -> float
        Final joint positions [rad or m] and rates [rad/s or m/s].
    final_hold : bool
        ``qd: hold``: also x'(T) = 0 (accelerations and current rates), a static state
        that the inputs' last node holds after T.
    final_vin : dict motor -> float
        V_in [V] of free motors at their last input node (T for piecewise-linear inputs,
        the last interval for piecewise-constant ones).
    objective : tuple of Term
    solver : SolverOptions
    """

    file: str
    name: str
    spec_path: Path
    model: object = field(repr=False, compare=False)
    horizon: Horizon = None
    intervals: int = DEFAULT_INTERVALS
    degree: int = DEFAULT_DEGREE
    free_inputs: tuple = ()
    parameterization: str = "piecewise_linear"
    bounds: Bounds = None
    final_q: dict = field(default_factory=dict)
    final_qd: dict = field(default_factory=dict)
    final_hold: bool = False
    final_vin: dict = field(default_factory=dict)
    objective: tuple = ()
    solver: SolverOptions = SolverOptions()


def is_task_file(path) -> bool:
    """True when the YAML file at ``path`` declares ``format: emdyn-task/1``."""
    try:
        doc = load_document(path)
    except SpecError:
        return False
    return isinstance(doc.data, dict) and doc.data.get("format") == FORMAT


def load_task(path) -> Task:
    """Read, validate and resolve a task file.

    Raises
    ------
    SpecError
        Every problem of the task (and of the spec it names), with file, line and field.
    """
    doc = load_document(path)
    return _TaskBuilder(doc).build()


class _TaskBuilder:
    def __init__(self, doc):
        self.doc = doc
        self.r = Reader(doc)
        self.horizon = None  # read before the objective, whose references are checked over it

    def build(self) -> Task:
        r, data = self.r, self.doc.data
        fmt = data.get("format") if isinstance(data, dict) else None
        if fmt == SPEC_FORMAT:  # not a task: say what it is, once (not one issue per spec key)
            r.error(("format",), f"this file is a model spec (run `emdyn simulate` on it, or name it in a task's "
                    f"`spec:`), not an optimal-input task (format '{FORMAT}')")
            raise SpecError(r.issues)
        if fmt != FORMAT:  # one issue, quoting nothing of a file that may be any file
            given = "" if not isinstance(fmt, str) else f" (it says format '{fmt[:40]}')"
            r.error(("format",), f"not an optimal-input task{given}: a task file starts with 'format: {FORMAT}'")
            raise SpecError(r.issues)
        if r.mapping((), data, required=("format", "spec", "optimize"), optional=TOP_KEYS) is None:
            raise SpecError(r.issues)
        spec_path = r.local_file(("spec",), data.get("spec", MISSING), "the model spec")
        if r.issues or spec_path is None:
            raise SpecError(r.issues)
        if not spec_path.is_file():
            r.error(("spec",), f"model spec '{spec_path}' does not exist")
            raise SpecError(r.issues)
        model = load(spec_path)  # its own SpecError, located in the spec file
        self.model = model
        self.motors = {m.name: m for m in model.spec.motors}
        self.joints = {lk.joint.name: lk for lk in model.tree.links if lk.nq == 1}
        opt = data.get("optimize", MISSING)
        p = ("optimize",)
        if r.mapping(p, opt, optional=OPTIMIZE_KEYS) is None:
            raise SpecError(r.issues)
        g = lambda key: opt.get(key, MISSING)
        horizon = self.horizon = self._horizon(p + ("horizon",), g("horizon"))
        intervals = self._integer(p + ("intervals",), g("intervals"), DEFAULT_INTERVALS, 1, 100000)
        degree = self._integer(p + ("degree",), g("degree"), DEFAULT_DEGREE, 1, MAX_DEGREE)
        free = self._free_inputs(p + ("free_inputs",), g("free_inputs"))
        param = r.choice(p + ("parameterization",), g("parameterization"), PARAMETERIZATIONS,
                         default="piecewise_linear")
        bounds = self._bounds(p + ("bounds",), g("bounds"), free)
        final_q, final_qd, final_vin = self._final(p + ("final",), g("final"), free)
        if bounds is not None:
            self._consistent(p, bounds, final_q, final_vin)
        objective = self._objective(p + ("objective",), g("objective"), horizon)
        solver = self._solver(p + ("solver",), g("solver"))
        if not model.spec.motors:
            r.error(("spec",), "the model has no motors, so there is no input to design")
        if r.issues:
            raise SpecError(r.issues)
        name = data.get("name") if isinstance(data.get("name"), str) else Path(self.doc.file).stem
        return Task(file=self.doc.file, name=name, spec_path=spec_path, model=model, horizon=horizon,
                    intervals=intervals, degree=degree, free_inputs=free, parameterization=param,
                    bounds=bounds, final_q=final_q, final_qd=final_qd, final_vin=final_vin, objective=objective,
                    final_hold=isinstance(g("final"), dict) and g("final").get("qd") == "hold",
                    solver=solver)

    # -- fields ----------------------------------------------------------------
    def _integer(self, path, value, default, lo, hi):
        if value is MISSING:
            return default
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            self.r.error(path, f"expected an integer in [{lo}, {hi}], got {value!r}")
            return default
        return value

    def _horizon(self, path, raw):
        r = self.r
        if isinstance(raw, dict):
            if r.mapping(path, raw, required=("free", "guess"), optional=HORIZON_KEYS) is None:
                return None
            free = r.boolean(path + ("free",), raw.get("free", MISSING), default=True)
            guess = r.quantity(path + ("guess",), raw.get("guess", MISSING), U.TIME, positive=True)
            if guess is None:
                return None
            if not free:
                return Horizon(guess)
            lo = r.quantity(path + ("min",), raw.get("min", MISSING), U.TIME, default=guess / FREE_T_RANGE,
                            positive=True)
            hi = r.quantity(path + ("max",), raw.get("max", MISSING), U.TIME, default=guess * FREE_T_RANGE,
                            positive=True)
            if lo is not None and hi is not None and not lo <= guess <= hi:
                r.error(path, f"need min <= guess <= max, got {lo:g} <= {guess:g} <= {hi:g} s")
            return Horizon(guess, True, lo or 0.0, hi or 0.0)
        T = r.quantity(path, raw, U.TIME, positive=True)
        return None if T is None else Horizon(T)

    def _free_inputs(self, path, raw):
        if raw is MISSING:
            return tuple(self.motors)
        if not isinstance(raw, list) or not raw:
            self.r.error(path, f"expected a list of motor names, got {raw!r}")
            return ()
        out = []
        for i, name in enumerate(raw):
            ok = self.r.reference(path + (i,), name, list(self.motors), "motor")
            if ok is not None and ok not in out:
                out.append(ok)
        return tuple(m for m in self.motors if m in out)  # model order

    def _per_motor(self, path, raw, dim, default_fn, keyword):
        """A scalar limit, ``keyword`` (the motor's own), ``none``, or {motor: limit}."""
        r = self.r
        out = {}
        if isinstance(raw, dict):
            for name in raw:
                r.reference(path + (name,), name, list(self.motors), "motor")
            for name, motor in self.motors.items():
                out[name] = self._limit(path + (name,), raw.get(name, MISSING), dim, motor, default_fn, keyword)
            return out
        if raw is MISSING or raw is None or raw == "none" or (keyword and raw == keyword[0]):
            return {name: self._limit(path, raw, dim, motor, default_fn, keyword) for name,
                    motor in self.motors.items()}
        value = None if self._misspelled(path, raw, dim, keyword) else \
            self.r.quantity(path, raw, dim, positive=True)  # one value for every motor: checked once
        return dict.fromkeys(self.motors, value)

    def _misspelled(self, path, raw, dim, keyword) -> bool:
        """True (and said at ``path``) when ``raw`` is a word but not a limit's keyword:
        'peek' for 'peak' is told so, with a suggestion, rather than "is not '<number> <unit>'"."""
        if not (isinstance(raw, str) and raw.isidentifier()):
            return False
        words = ["none"] + ([keyword[0]] if keyword else [])
        self.r.error(path, f"'{raw}' is neither a {dim.name} nor a keyword{suggestion(raw, words)}")
        return True

    def _limit(self, path, raw, dim, motor, default_fn, keyword):
        if raw is MISSING:
            return default_fn(motor)
        if raw == "none" or raw is None:
            return None
        if keyword and raw == keyword[0]:
            return keyword[1](motor)
        if self._misspelled(path, raw, dim, keyword):
            return None
        return self.r.quantity(path, raw, dim, positive=True)

    def _bounds(self, path, raw, free):
        r = self.r
        if raw is MISSING:
            raw = {}
        if r.mapping(path, raw, optional=BOUND_KEYS) is None:
            raw = {}
        g = lambda key: raw.get(key, MISSING)
        if isinstance(g("vin"), dict):  # a V_in bound is on a designed input: a fixed one's is ignored
            for name in g("vin"):
                if name in self.motors and free and name not in free:
                    r.error(path + ("vin", name), f"motor '{name}' keeps its spec input (free_inputs: "
                            f"{list(free)}): a V_in bound applies to free inputs only")
        bus = ("bus", lambda m: m.bus_voltage)
        peak = ("peak", lambda m: m.peak_current)
        vin = self._per_motor(path + ("vin",), g("vin"), U.VOLTAGE, default_vin_limit, bus)
        vt = self._per_motor(path + ("terminal_voltage",), g("terminal_voltage"), U.VOLTAGE, bus[1], bus)
        cur = self._per_motor(path + ("current",), g("current"), U.CURRENT, peak[1], peak)
        amp = self._per_motor(path + ("amplifier",), g("amplifier"), U.VOLTAGE, lambda m: None, bus)
        for name, motor in self.motors.items():
            if amp[name] is not None and motor.driver.type != "current_feedback":
                r.error(path + ("amplifier",), f"motor '{name}' has a {motor.driver.type} driver: no amplifier "
                        "output to bound")
        if self.model.spec.mode == "ideal":
            # ideal torques: no motor current state and no driver amplifier to bound (the
            # transcription bounds states and outputs of the model: it would drop a current
            # bound silently and fail deep inside on an amplifier bound)
            for key, given in (("current", cur), ("amplifier", amp)):
                if g(key) is not MISSING and any(v is not None for v in given.values()):
                    r.error(path + (key,), f"the spec's mode is ideal (motors replaced by the torques they "
                            f"command): no motor {key} to bound; bound 'vin', or use a spec in mode motor")
            cur = dict.fromkeys(cur)
            amp = dict.fromkeys(amp)
        joints = {}
        jraw = g("joints")
        if jraw is not MISSING:
            r.named_mappings(path + ("joints",), jraw)  # the issue when it is no mapping of names
            for name, rng in (jraw.items() if isinstance(jraw, dict) else ()):
                jp = path + ("joints", name)
                if r.reference(jp, name, list(self.joints), "joint") is None:
                    continue
                dim = U.ANGLE if self.joints[name].joint.type == "revolute" else U.LENGTH
                vals = r.vector(jp, rng, dim, n=2)
                if vals is not None:
                    if not vals[0] < vals[1]:
                        r.error(jp, f"range [{vals[0]:g}, {vals[1]:g}] must have lower < upper")
                    else:
                        joints[name] = vals
        # a joint the task gives no range keeps the spec's position limits (a URDF's <limit>)
        for name, lk in self.joints.items():
            lim = lk.joint.limits
            if name not in joints and lim is not None and lim.position is not None:
                joints[name] = tuple(lim.position)
                r.defaults.append(f"{field_name(path + ('joints', name))} = [{lim.position[0]:g}, "
                                  f"{lim.position[1]:g}] (the spec's limits)")
        return Bounds(vin, vt, cur, amp, joints)

    def _consistent(self, path, bounds, final_q, final_vin):
        """Bounds that the boundary conditions break make the task infeasible before any
        dynamics: said here, at the field, instead of by IPOPT as "infeasible"."""
        r = self.r
        x0 = dict(zip(self.model.state_names, self.model.default_x0()))
        for name, (lo, hi) in bounds.joints.items():
            jtype = self.joints[name].joint.type
            show = lambda v, jtype=jtype: U.joint_position_text(v, jtype)
            span = f"[{show(lo)}, {show(hi)}]"
            q0 = x0.get(f"{name}.q")
            if q0 is not None and not lo <= q0 <= hi:
                r.error(path + ("bounds", "joints", name), f"the spec's initial position {show(q0)} of joint "
                        f"'{name}' lies outside this range {span}")
            qT = final_q.get(name)
            if qT is not None and not lo <= qT <= hi:
                r.error(path + ("final", "q", name), f"final position {show(qT)} lies outside the range {span} "
                        f"of bounds.joints.{name}")
        for name, v in final_vin.items():
            limit = bounds.vin.get(name)
            if limit is not None and abs(v) > limit:
                r.error(path + ("final", "vin", name), f"final input {v:.6g} V exceeds the |V_in| bound "
                        f"{limit:.6g} V of motor '{name}'")

    def _final(self, path, raw, free):
        r = self.r
        if raw is MISSING:
            return {}, {}, {}
        if r.mapping(path, raw, optional=("q", "qd", "vin")) is None:
            return {}, {}, {}
        out = []
        for key in ("q", "qd"):
            val = raw.get(key, MISSING)
            if val is MISSING:
                out.append({})
            elif key == "qd" and val in ("rest", "hold"):
                out.append(dict.fromkeys(self.joints, 0.0))
            elif isinstance(val, dict):
                d = {}
                for name, v in val.items():
                    fp = path + (key, name)
                    if r.reference(fp, name, list(self.joints), "joint") is None:
                        continue
                    rot = self.joints[name].joint.type == "revolute"
                    dim = (U.ANGLE if rot else U.LENGTH) if key == "q" else (U.ANGULAR_VELOCITY if rot else U.VELOCITY)
                    x = r.quantity(fp, v, dim)
                    if x is not None:
                        d[name] = x
                out.append(d)
            else:
                r.error(path + (key,), "expected a mapping {joint: value}" + (" or 'rest' or 'hold'" if key == "qd" else
                                                                              ""))
                out.append({})
        return out[0], out[1], self._final_vin(path + ("vin",), raw.get("vin", MISSING), free)

    def _final_vin(self, path, raw, free):
        """``{motor: V_in at the last input node}`` [V] of free motors."""
        r = self.r
        if raw is MISSING:
            return {}
        if not isinstance(raw, dict):
            r.error(path, "expected a mapping {motor: voltage}")
            return {}
        out = {}
        for name, v in raw.items():
            fp = path + (name,)
            if name in self.motors and name not in free:  # a motor, but one that keeps its spec input
                r.error(fp, f"motor '{name}' keeps its spec input (free_inputs: {list(free)}): only a free input "
                        f"has a final value to set")
                continue
            if r.reference(fp, name, list(free), "free input") is None:
                continue
            x = r.quantity(fp, v, U.VOLTAGE)
            if x is not None:
                out[name] = x
        return out

    def _objective(self, path, raw, horizon):
        r = self.r
        if r.mapping(path, raw, optional=tuple(TERMS)) is None:
            return ()
        if not raw:
            r.error(path, f"give at least one term of {list(TERMS)}")
        terms = []
        for kind, val in raw.items():
            if kind not in TERMS:
                continue
            tp = path + (kind,)
            opts = {}
            if isinstance(val, dict):
                if r.mapping(tp, val, required=TERMS[kind], optional=("weight",) + TERMS[kind]) is None \
                        or any(key not in val for key in TERMS[kind]):  # (the missing key is reported)
                    continue
                weight = r.quantity(tp + ("weight",), val.get("weight", MISSING), U.DIMENSIONLESS, default=1.0,
                                    nonnegative=True)
                opts = val
            else:
                weight = r.quantity(tp, val, U.DIMENSIONLESS, nonnegative=True)
                if TERMS[kind]:
                    r.error(tp, f"'{kind}' needs a mapping with {list(TERMS[kind])}")
                    continue
            if weight is None:
                continue
            if kind == "final_time" and horizon is not None and not horizon.free:
                r.error(tp, "final_time needs a free horizon: horizon: {free: true, guess: ...}")
            signals = self._references(tp + ("signals",), opts["signals"]) if kind == "tracking" else ()
            elements = self._elements(tp + ("elements",), opts["elements"]) if kind == "residual_vibration" else ()
            terms.append(Term(kind, weight, signals, elements))
        return tuple(terms)

    def _references(self, path, raw):
        r = self.r
        if not isinstance(raw, dict) or not raw:
            r.error(path, "expected a mapping {signal name: reference}")
            return ()
        names = self.model.output_names
        out = []
        for name, ref in raw.items():
            sp = path + (name,)
            if r.reference(sp, name, names, "signal") is None:
                continue
            unit = self.model.output_units[names.index(name)]
            dim = U.dimension_of(unit)
            signal = self._reference_signal(sp, ref, dim)
            if signal is not None and self._finite_over_horizon(sp, signal):
                out.append((name, signal))
        return tuple(out)

    def _finite_over_horizon(self, path, signal) -> bool:
        """A reference that is not a finite number somewhere in the horizon (``1/0``,
        ``log(t)`` at 0) is refused at its field; IPOPT would only call it infeasible."""
        horizon = self.horizon
        span = (horizon.upper if horizon.free else horizon.T) if horizon is not None else 1.0
        times = np.linspace(0.0, span, REFERENCE_SAMPLES)
        with np.errstate(all="ignore"):
            values = np.broadcast_to(np.asarray(signal.value(times), dtype=float), times.shape)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            self.r.error(path, f"the reference is {values[bad[0]]} at t = {times[bad[0]]:.6g} s; it must be a "
                         f"finite number over the horizon [0, {span:g}] s")
            return False
        return True

    def _reference_signal(self, path, ref, dim):
        r = self.r
        if isinstance(ref, dict):
            if r.mapping(path, ref, required=("times", "values"), optional=("times", "values", "interpolation")) \
                    is None:
                return None
            times = r.number_list(path + ("times",), ref.get("times", MISSING), U.TIME)
            values = r.number_list(path + ("values",), ref.get("values", MISSING), dim)
            interp = r.choice(path + ("interpolation",), ref.get("interpolation", MISSING), ("linear", "hold"),
                              default="linear")
            if times is None or values is None or interp is None:
                return None
            try:
                return sig.TableSignal(times, values, interp)
            except ValueError as exc:
                r.error(path, str(exc))
                return None
        if isinstance(ref, (int, float)) and not isinstance(ref, bool):
            v = r.quantity(path, ref, dim)
            return None if v is None else sig.constant(v)
        if isinstance(ref, str):
            if U.is_quantity_text(ref):  # a number with a unit: checked as a quantity (3 V for an angle)
                v = r.quantity(path, ref, dim)
                return None if v is None else sig.constant(v)
            try:
                return sig.ExpressionSignal(ref)
            except ExpressionError as exc:
                r.error(path, f"invalid reference expression: {exc}")
                return None
        r.error(path, "a reference is a number, an expression of t, or {times, values}")
        return None

    def _elements(self, path, raw):
        valid = [f.name for f in self.model.spec.force_elements if isinstance(f, SpringDamper)]
        if not isinstance(raw, list) or not raw:
            self.r.error(path, "expected a list of spring_damper element names")
            return ()
        return tuple(n for i, n in enumerate(raw) if self.r.reference(path + (i,), n, valid, "force element"))

    def _solver(self, path, raw):
        r = self.r
        if raw is MISSING:
            return SolverOptions()
        if r.mapping(path, raw, optional=SOLVER_KEYS) is None:
            return SolverOptions()
        g = lambda key: raw.get(key, MISSING)
        tol = r.quantity(path + ("tol",), g("tol"), U.DIMENSIONLESS, default=DEFAULT_TOL, positive=True)
        return SolverOptions(
            max_iter=self._integer(path + ("max_iter",), g("max_iter"), DEFAULT_MAX_ITER, 0, 10**7),
            tol=tol if tol is not None else DEFAULT_TOL,
            hessian=r.choice(path + ("hessian",), g("hessian"), HESSIANS, default="exact") or "exact",
            print_level=self._integer(path + ("print_level",), g("print_level"), 0, 0, 12),
            warm_start=r.choice(path + ("warm_start",), g("warm_start"), WARM_STARTS, default="simulation")
            or "simulation",
            continuation=r.choice(path + ("continuation",), g("continuation"), CONTINUATIONS, default="friction")
            or "friction",
            refine=self._integer(path + ("refine",), g("refine"), DEFAULT_REFINE, 0, 10),
            expand=r.boolean(path + ("expand",), g("expand"), default=True) is not False,
        )


def default_vin_limit(motor) -> float:
    """Default |V_in| limit [V]: R1 * I_peak for a current-feedback driver -- the input that
    commands the peak current (seed Eq. 24, ``I = V_in / R1``) -- else the bus voltage."""
    if motor.driver.type == "current_feedback":
        return motor.driver.sense_resistance * motor.peak_current
    return motor.bus_voltage
