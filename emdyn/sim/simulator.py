"""The compiled simulator of a model: one C call per simulation.

``sim = emdyn.compile(model)`` generates the model's C, compiles it with the runtime
(cached by content) and loads it; ``sim.simulate(...)`` integrates in C and returns a
:class:`~emdyn.sim.result.Result`. Parameters and inputs are runtime data of the compiled
code: overriding them never recompiles. Defaults are those of :mod:`emdyn.sim.options`.
"""

from __future__ import annotations

import logging
import math
import sys
from numbers import Real

import numpy as np

from emdyn.codegen.build import build_model
from emdyn.codegen.emit import c_name, descriptor_symbol, generate, model_prefix
from emdyn.electrical import signals as sig
from emdyn.errors import CompileError, SimulationError
from emdyn.runtime.binding import (
    STATUS_NAMES,
    Instrumentation,
    IntegratorOptions,
    Library,
    PinnedArray,
    per_state,
    pinned,
)
from emdyn.sim.closed_loop import run_closed_loop
from emdyn.sim.options import (
    BAD_INPUT,
    DEFAULT_ATOL,
    DEFAULT_CONSTRAINT_TOL,
    DEFAULT_N_OUT,
    DEFAULT_RTOL,
    PROGRESS_AFTER,
    PROGRESS_STEPS,
    output_grid,
    output_times,
    positive_time,
)
from emdyn.sim.result import Result, SolverInfo

log = logging.getLogger("emdyn.codegen")


def compile(model, *, rebuild: str = "auto", cache_dir=None, flags=None, compiler=None) -> Simulator:
    """Generate ``model``'s C, compile it with the runtime (content-hashed cache) and load it.

    Parameters
    ----------
    model : emdyn.model.Model
    rebuild : {"auto", "always", "never"}
        ``auto``: reuse a cached library with the same key; ``always``: compile and replace
        it; ``never``: fail with CompileError rather than compile.
    cache_dir : path, optional
        Default ``$EMDYN_CACHE``, else the platform's user cache folder.
    flags : sequence of str, optional
        Compile flags of the model library and of the runtime library (default: the model's
        :data:`emdyn.codegen.compiler.DEFAULT_FLAGS`, the runtime's
        :data:`emdyn.codegen.build.RUNTIME_FLAGS`).
    compiler : str, optional
        C compiler command (default ``$CC``, else ``cc``).

    Returns
    -------
    Simulator
    """
    model.require_states("compile and simulate")
    generated, runtime, build = build_model(model.dae, model.spec, rebuild=rebuild, cache_dir=cache_dir,
                                            flags=flags, compiler=compiler)
    try:
        return Simulator(model, generated, build, runtime)
    except CompileError as exc:
        if rebuild == "never" or not (build.cache_hit or runtime.cache_hit):
            raise
        # a cached library that does not load as one of ours (an entry tampered with to pass
        # its digest check): built again in its place, once
        log.warning("%s; compiling again", exc)
        generated, runtime, build = build_model(model.dae, model.spec, rebuild="always", cache_dir=cache_dir,
                                                flags=flags, compiler=compiler)
        return Simulator(model, generated, build, runtime)


def as_signal(value) -> sig.Signal:
    """An input override as a signal: a Signal, a number (constant), an expression of
    ``t`` (text), or ``(times, values)`` (linear table)."""
    if type(value) in (sig.TableSignal, sig.ExpressionSignal):
        return value
    if isinstance(value, sig.Signal):
        # the C evaluates a signal's encoding unchecked (a program's constant indices, a
        # table's point count): only emdyn's own signal types make one that is sound
        raise TypeError(f"an input signal must be one of emdyn's (a table or an expression: emdyn.electrical."
                        f"signals.TableSignal, step, sine, constant, or text), got a {type(value).__name__}")
    if isinstance(value, Real) and not isinstance(value, bool):  # (True is no voltage)
        return sig.constant(float(value))
    if isinstance(value, str):
        return sig.ExpressionSignal(value)
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return sig.TableSignal(tuple(map(float, value[0])), tuple(map(float, value[1])), "linear")
    raise TypeError(f"an input is a Signal, a number, an expression string or (times, values); got "
                    f"{type(value).__name__}")


class Simulator:
    """A model compiled to C, ready to simulate. Read-only; cheap to call repeatedly.

    Attributes
    ----------
    model : emdyn.model.Model
    generated : GeneratedModel
        The emitted C (file name -> text); on a cache hit made when first read.
    build : BuildResult
        The model library: path, cache key, whether it was a cache hit, compile time.
    runtime : BuildResult
        The C runtime library (shared by all models).
    """

    def __init__(self, model, generated, build, runtime):
        self.model = model
        self._generated = generated
        self.build = build
        self.runtime = runtime
        self._lib = Library(runtime.path, build.path, descriptor_symbol(model_prefix(c_name(model.dae))))
        # per-call constants of the nominal case (private arrays, never handed out) and of
        # the model: every line of Python per call is a visible share of a short simulation
        # (benchmarks/README.md, "Design measurements: Python overhead of a simulation")
        self._p_nominal = pinned(model.parameter_vector(None))
        self._x0_nominal = model.default_x0()
        self._xd0_guess = np.zeros_like(self._x0_nominal)
        self._tstops_last = (None, None, ())  # (signals, end time, breakpoints)
        self._input_names = tuple(i.name for i in model.inputs)
        self._nominal_signals = tuple(i.signal for i in model.inputs)
        self._names = (model.state_names, model.output_names, model.output_units,
                       tuple(m.joint for m in model.spec.motors))

    def _breakpoints(self, signals, t_end: float) -> PinnedArray:
        """Sorted input breakpoints in (0, t_end] [s]: the integrator restarts there; one at
        t_end itself makes the outputs there take the inputs' left limit, as the state
        reached was integrated with it (runtime/programs/main.c lists every breakpoint, so does
        the same)."""
        last_signals, last_end, last = self._tstops_last
        if last_end == t_end and (last_signals is signals or (
                last_signals is not None and len(last_signals) == len(signals) and all(
                    a is b for a, b in zip(last_signals, signals)))):
            return last
        times = set()
        for name, s in zip(self._input_names, signals):
            try:
                times.update(float(b) for b in s.jumps(window=(0.0, t_end)) if 0.0 < b <= t_end)
            except ValueError as exc:  # a floor/ceil of t jumping too often to restart at each jump
                raise ValueError(f"input {name}: {exc}; a restart at each jump would be too many: use a hold table "
                                 f"or a shorter run") from None
        tstops = pinned(sorted(times))  # shared by the runs with these signals
        self._tstops_last = (tuple(signals), t_end, tstops)
        return tstops

    def _start(self, params, x0) -> tuple:
        """The parameter vector and the initial state of a run: the nominal ones, or with
        ``params`` overridden (closed loops then assembled again), or ``x0`` as given."""
        model = self.model
        p = model.parameter_vector(params) if params else self._p_nominal
        if x0 is not None:
            x0v = np.asarray(x0, dtype=float)
        elif params and model.has_loops:  # new lengths: assemble the loops again
            x0v, _ = model.initial_state(params)
        else:
            x0v = self._x0_nominal
        if x0v.shape != self._x0_nominal.shape:
            raise ValueError(f"`x0` must have {len(model.state_names)} entries {model.state_names}, got {x0v.shape}")
        return p, x0v

    def _signals(self, inputs):
        if not inputs:
            return self._nominal_signals
        names = list(self._input_names)
        signals = list(self._nominal_signals)
        for key, value in inputs.items():
            name = key if key in names else f"{key}.vin"
            if name not in names:
                raise KeyError(f"unknown input '{key}'; inputs are {names}")
            signals[names.index(name)] = as_signal(value)
        return signals

    @property
    def generated(self):
        """The model's generated C (:class:`~emdyn.codegen.emit.GeneratedModel`)."""
        if self._generated is None:  # a cache hit keyed by the model's inputs made none
            self._generated = generate(self.model.dae)
        return self._generated

    def simulate(self, t_end: float, dt: float | None = None, *, t_eval=None, rtol: float = DEFAULT_RTOL,
                 atol=DEFAULT_ATOL, x0=None, params=None, inputs=None, max_step: float = 0.0,
                 min_step: float = 0.0, first_step: float = 0.0, max_order: int = 5, max_steps: int = 500000,
                 progress: bool | None = None, measure_time: bool = False,
                 constraint_tol: float = DEFAULT_CONSTRAINT_TOL, order_wait: bool = False) -> Result:
        """Integrate from t = 0 to ``t_end`` [s].

        Parameters
        ----------
        t_end : float
            Final time [s].
        dt : float, optional
            Output spacing [s]; or give ``t_eval`` (increasing times in [0, t_end]).
        rtol : float
            Relative tolerance of the local error test.
        atol : float or array
            Absolute tolerance per state [SI].
        x0 : array, optional
            Initial state (default: the spec's q0, qd0, zero currents).
        params : dict, optional
            ``{parameter name: SI value}``; short names such as ``m1.gear`` work.
        inputs : dict, optional
            ``{"m1": value}`` or ``{"m1.vin": value}``, value as for :func:`as_signal`.
        max_step, min_step, first_step : float
            Step limits [s]; 0 = automatic.
        max_order : int
            Highest BDF order (1-5).
        max_steps : int
            Budget of accepted steps.
        progress : bool, optional
            Progress on stderr; default: when stderr is a terminal and the run is long.
        measure_time : bool
            Measure the wall time spent inside generated model code (benchmarks).
        constraint_tol : float
            Closed loops: largest closure-row residual the corrector accepts [m, rad,
            m/s, rad/s]; 0 leaves it to the Newton tolerance.
        order_wait : bool
            Lower the BDF order only after k + 1 steps at order k (CVODE's rule; default:
            the DASSL/IDA rule, which lowers it as soon as the error estimates say so). For
            inputs that jump every few milliseconds, as :meth:`closed_loop` (which always
            uses it) plays them: each restart's transient then ends at a high order rather
            than at 1-2 (runtime/bdf.h, "Order selection"; benchmarks/README.md, "Design
            measurements: Order wait in the closed loop").

        Raises
        ------
        SimulationError
            When the integrator fails: says when and why, ``.result`` holds the
            trajectory up to then.
        """
        model = self.model
        t_end = positive_time("t_end", t_end)
        if t_eval is not None:
            if dt is not None:
                raise ValueError("give `dt` or `t_eval`, not both")
            t_out = output_times(t_eval, t_end)
        elif dt is not None:
            t_out = output_grid(t_end, dt)
        else:
            t_out = np.linspace(0.0, t_end, DEFAULT_N_OUT)
        if not (isinstance(constraint_tol, Real) and constraint_tol >= 0 and math.isfinite(constraint_tol)):
            raise ValueError(f"`constraint_tol` must be a finite number >= 0 (0: off), got {constraint_tol!r}")
        p, x0v = self._start(params, x0)
        signals = self._signals(inputs)
        state_names, output_names, output_units, driven_joints = self._names
        nx = len(x0v)
        if isinstance(atol, (float, int)) and not isinstance(atol, bool):  # kept a number (the C block takes it)
            atol_v, atol_info = float(atol), (float(atol),) * nx
        else:
            atol_v = per_state(atol, nx)
            atol_info = tuple(atol_v.tolist())
        t_last = float(t_out[-1])
        tstops = self._breakpoints(signals, t_last)
        # always installed, so that Ctrl-C stops a long run (Python sees the signal only in
        # Python code); the C calls it only once the run has taken PROGRESS_AFTER of wall time
        reporter = _Progress(t_last, progress)
        ny = len(output_names)
        try:
            options = IntegratorOptions(rtol=rtol, atol=atol_v, h_init=first_step, h_max=max_step, h_min=min_step,
                                        max_order=max_order, max_steps=max_steps,
                                        constraint_tol=constraint_tol if model.has_loops else 0.0,
                                        order_wait=order_wait)
            hooks = Instrumentation(measure_time=measure_time, progress=reporter,
                                    progress_interval=t_last / PROGRESS_STEPS, progress_after=PROGRESS_AFTER)
            run = self._lib.run(p=p, signals=signals, t0=0.0, x0=x0v, xd0=self._xd0_guess, t_out=t_out,
                                tstops=tstops, options=options, hooks=hooks)
        finally:
            reporter.done()
        n = run.n_done
        info = SolverInfo.of_run(STATUS_NAMES[run.status] if 0 <= run.status < len(STATUS_NAMES) else str(run.status),
                                 run.message, float(rtol), atol_info, run.stats, run.model_seconds,
                                 run.total_seconds)
        trajectory = run.trajectory
        t_done, x_done, xd_done = t_out[:n], trajectory[0, :n], trajectory[1, :n]
        lib = self._lib

        groups = model.dae.output_groups

        def outputs(group=-1):  # on the first read of an output (Result.y), or of one group's
            width = ny if group < 0 else groups[group][1] - groups[group][0]
            return lib.outputs(p=p, signals=signals, t0=0.0, tstops=tstops, t=t_done, x=x_done, xd=xd_done,
                               ny=width, rtol=rtol, atol=atol_v, group=group)

        result = Result(model.name, model.spec.mode, t_done, state_names, x_done, xd_done,
                        output_names, output_units, outputs, info, complete=run.status == 0,
                        driven_joints=driven_joints, states_exact=not model.has_loops, output_groups=groups)
        if run.status == BAD_INPUT:  # an argument the C refused (rtol = 0, a NaN in x0...): no run to keep
            raise ValueError(f"simulation of '{model.name}' not started: {run.message}")
        if run.status != 0:
            t_fail = run.stats["t_reached"]
            raise SimulationError(f"simulation of '{model.name}' failed: {info.status}: {run.message} "
                                  f"({n} of {len(t_out)} output times computed; the partial result is "
                                  f"attached as .result)", t=t_fail, reason=f"{info.status}: {run.message}",
                                  result=result)
        return result


    def closed_loop(self, controller, period: float, t_end: float, *, dt: float | None = None, t_eval=None,
                    rtol: float = DEFAULT_RTOL, atol=DEFAULT_ATOL, x0=None, params=None, max_step: float = 0.0,
                    max_order: int = 5, max_steps_per_sample: int = 500000,
                    constraint_tol: float = DEFAULT_CONSTRAINT_TOL) -> Result:
        """Simulate under a sampled controller: ``controller(t, state)`` is called at
        ``t = 0, period, 2 period, ...`` and the inputs it returns are held until the next
        sample (zero-order hold, as a digital controller's DAC holds them).

        Parameters
        ----------
        controller : callable
            ``controller(t, state) -> inputs``. ``t`` [s] is the sample time; ``state`` a
            read-only mapping of the states at ``t`` by name (``state["j1.q"]`` [rad],
            ``state["j1.qd"]`` [rad/s], ``state["m1.i"]`` [A]; ``state.x`` is the array in
            ``model.state_names`` order). Return ``{input or motor name: value}`` setting
            every input (``{"m1": 12.0}`` or ``{"m1.vin": 12.0}``, [V]), or one number per
            input in ``model.inputs`` order. The spec's own input signals are not used.
        period : float
            Sample period [s]. The last interval ends at ``t_end`` and is shorter when
            ``period`` does not divide it.
        t_end : float
            Final time [s].
        dt : float, optional
            Output spacing [s] (states between samples show the electrical transients the
            held inputs cause); or give ``t_eval`` (non-decreasing times in [0, t_end]).
            Default: outputs at the sample times.
        rtol, atol, x0, params, max_step, max_order, constraint_tol
            As for :meth:`simulate` (with ``order_wait``, see there). Every sample
            restarts the integrator, which costs accuracy at a given rtol: CVODES, run
            sample by sample, is closer to the reference at the same rtol
            (benchmarks/README.md, "Design measurements: Order wait in the closed loop").
        max_steps_per_sample : int
            Budget of integrator steps in one sample interval.

        Returns
        -------
        Result
            States and outputs at the output times; the held inputs are the outputs
            ``<motor>.vin`` (at a sample time the value held up to it, the left limit, as
            at any input step: the value set there shows from the next output time on).
            ``solver.stats`` sums the counters over the samples (each sample is a
            restart: the held input jumps there).

        Raises
        ------
        SimulationError
            When the integrator fails, or the controller raises or returns something
            that is not one finite value per input: says at which sample and why, with
            the trajectory up to then as ``.result`` (and the controller's exception as
            ``__cause__``). Ctrl-C raises KeyboardInterrupt, as in :meth:`simulate`,
            without the samples so far; so does a controller that raises KeyboardInterrupt,
            SystemExit or GeneratorExit (requests to stop, not failures of the controller:
            they propagate unchanged).
        """
        model = self.model
        if not (isinstance(constraint_tol, Real) and constraint_tol >= 0 and math.isfinite(constraint_tol)):
            raise ValueError(f"`constraint_tol` must be a finite number >= 0 (0: off), got {constraint_tol!r}")
        p, x0v = self._start(params, x0)
        return run_closed_loop(self._lib, model, p, x0v, controller, period, t_end, dt=dt, t_eval=t_eval, rtol=rtol,
                               atol=atol, max_step=max_step, max_order=max_order,
                               max_steps_per_sample=max_steps_per_sample,
                               constraint_tol=constraint_tol if model.has_loops else 0.0)


class _Progress:
    """``t = 1.20 / 3.00 s (40 %)`` on stderr, for runs that take a while (the C calls it
    only after PROGRESS_AFTER of wall time, at PROGRESS_STEPS points of the run).

    ``show``: True, False, or None for "when stderr is a terminal", asked at the first
    report (so a short run never asks). A closed or full stderr is not an error of the run.
    """

    def __init__(self, t_end: float, show: bool | None):
        self.t_end = t_end
        self.show = show
        self.shown = False

    def __call__(self, t: float) -> None:
        if self.show is None:
            try:
                self.show = bool(sys.stderr.isatty())
            except (AttributeError, OSError, ValueError):  # no stderr, or a closed one
                self.show = False
        if not self.show:
            return
        try:
            sys.stderr.write(f"\r  t = {t:.4g} / {self.t_end:.4g} s ({100 * t / self.t_end:3.0f} %)")
            sys.stderr.flush()
            self.shown = True
        except (OSError, ValueError):  # closed or full: stop showing, go on integrating
            self.show = False

    def done(self) -> None:
        if self.shown and self.show:
            try:
                sys.stderr.write("\n")
            except (OSError, ValueError):
                pass
