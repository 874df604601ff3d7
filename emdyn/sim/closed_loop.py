"""A sampled controller in the loop: the controller runs in Python at a fixed period, the
model integrates in C between samples with the inputs held (zero-order hold).

This is how a digital motion controller drives a robot: at each sample ``t_k = k T`` it
reads the measurable states (joint positions and velocities from the encoders, motor
currents from the drivers' current sense) and sets the driver inputs, which its DAC
holds until the next sample. The seed's point is that the motion then depends on the
motor's electrical dynamics, so the controller must be designed on that model.

Each sample interval is one C run (:meth:`emdyn.runtime.binding.Library.run`) that
starts from the state the last one reached: the held input jumps at ``t_k``, so the
integrator restarts there with a consistent derivative, exactly as ``simulate`` restarts
at a declared input step. The controller is called once per sample, never per
integrator step.

The runs use the integrator's ``order_wait`` (runtime/bdf.h, "Order selection"): the
order is lowered only after k + 1 steps at order k, as CVODE does. With the DASSL/IDA
rule that ``simulate`` keeps, the order falls to 1-2 as each sample's current transient
ends and has no constant steps to climb back before the next sample; with the wait the
closed loop is several times more accurate at the same rtol for a few percent more steps.
The open-loop run does not gain from it (its error grows, for more steps), so
``simulate`` does not use it (benchmarks/README.md, "Design measurements: Order wait in
the closed loop").
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from numbers import Integral, Real

import numpy as np

from emdyn.electrical import signals as sig
from emdyn.errors import SimulationError
from emdyn.runtime.binding import MAX_STEPS_LIMIT, STATUS_NAMES, EncodedSignals, IntegratorOptions, per_state
from emdyn.sim.options import BAD_INPUT, output_grid, output_times
from emdyn.sim.result import Result, SolverInfo
from emdyn.spec.limits import MAX_MAGNITUDE

#: Counters of the C runs that add up over the samples (the others describe the last run).
SUMMED_STATS = ("steps", "residual_evals", "newton_evals", "factorizations", "newton_iters",
                "error_test_failures", "newton_failures", "restarts")
#: Most samples of one run: t_end / period beyond this is a mistake (1e-9 s for 1e3 s
#: would allocate 1e12 sample times), and would take hours at the cost of a sample
#: (benchmarks/README.md, "Design measurements: Cost of a closed-loop sample").
MAX_SAMPLES = 10_000_000
#: ``Result.solver.status`` of a run the controller ended (raised, or returned no valid
#: inputs); an integrator failure keeps the integrator's status name.
CONTROLLER_FAILED = "CONTROLLER_FAILED"


class StateView(Mapping):
    """The states at a sample instant, read-only: ``state["j1.q"]`` [SI], or
    ``state.x`` as an array in ``Model.state_names`` order (a copy per sample)."""

    __slots__ = ("x", "_index")

    def __init__(self, x: np.ndarray, index: dict):
        x.flags.writeable = False  # the controller reads the plant; writing is a bug to show
        self.x = x
        self._index = index

    def __getitem__(self, name: str) -> float:
        try:
            return float(self.x[self._index[name]])
        except KeyError:
            raise KeyError(f"no state '{name}'; states are {list(self._index)}") from None

    def __iter__(self):
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def __repr__(self) -> str:
        return "StateView(" + ", ".join(f"{n}={self.x[i]:.6g}" for n, i in self._index.items()) + ")"


class HeldInputs(EncodedSignals):
    """One constant input per driver, encoded once; :meth:`hold` writes the next sample's
    values into the C structs in place (encoding new signal objects each sample would
    cost more than the C run of a sample: benchmarks/README.md, "Design measurements:
    Cost of a closed-loop sample")."""

    def __init__(self, n: int):
        super().__init__([sig.constant(0.0) for _ in range(n)])

    def hold(self, values) -> None:
        for table, value in zip(self.values, values):
            table[0] = value  # a constant is a one-point table


def sample_times(t_end: float, period: float) -> np.ndarray:
    """``0, T, 2T, ...`` below ``t_end``, then ``t_end`` [s] (the last interval may be
    short): the output grid of :func:`emdyn.sim.options.output_grid` with spacing T."""
    return output_grid(t_end, period)


#: numpy dtype kinds of a numeric command: signed and unsigned integers, floats.
_NUMBER_KINDS = "iuf"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _held_values(command, input_names: tuple, t: float) -> list:
    """The controller's return value as one float per input, in model order.

    ``command`` is a mapping ``{input or motor name: value}`` (every input must be set:
    a motor the controller forgot would silently keep an old voltage) or a sequence of
    ``len(input_names)`` numbers.
    """
    n = len(input_names)
    if isinstance(command, Mapping):
        values = [None] * n
        for key, value in command.items():
            name = key if key in input_names else f"{key}.vin"
            if name not in input_names:
                raise ValueError(f"the controller set an unknown input '{key}' at t = {t:.6g} s; inputs are "
                                 f"{list(input_names)}")
            if values[input_names.index(name)] is not None:
                raise ValueError(f"the controller set {name} twice at t = {t:.6g} s (as '{name}' and as "
                                 f"'{name[:-len('.vin')]}')")
            values[input_names.index(name)] = value
        missing = [input_names[i] for i, v in enumerate(values) if v is None]
        if missing:
            raise ValueError(f"the controller set no value for {missing} at t = {t:.6g} s; it must set every "
                             f"input {list(input_names)}")
    else:
        try:
            if command is None or isinstance(command, (str, bytes, np.ma.MaskedArray)):
                raise TypeError
            array = np.asarray(command)
            if array.dtype.kind not in _NUMBER_KINDS:  # bools, text, objects (10**400), mixed lists
                raise TypeError
            values = list(array.astype(float).ravel())
        except (TypeError, ValueError):
            raise ValueError(f"the controller returned {type(command).__name__} at t = {t:.6g} s; return a "
                             f"mapping {{input name: value}} or {_count(n, 'number')} in the order "
                             f"{list(input_names)}") from None
        if len(values) != n:
            raise ValueError(f"the controller returned {_count(len(values), 'value')} at t = {t:.6g} s; the model has "
                             f"{_count(n, 'input')} {list(input_names)}")
    out = []
    for name, value in zip(input_names, values):
        if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in _NUMBER_KINDS:
            value = value[()]  # a 0-d array is its number, in a mapping as in a sequence
        number = isinstance(value, (Real, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_))
        try:
            as_float = float(value) if number else math.nan
        except OverflowError:  # an int beyond any double (10**400)
            as_float, number = math.nan, False
        if not number or not math.isfinite(as_float):
            shown = as_float if number else repr(value)
            raise ValueError(f"the controller set {name} = {shown} at t = {t:.6g} s; a finite number is required")
        if abs(as_float) > MAX_MAGNITUDE:  # the bound of every signal value (a spec's too)
            raise ValueError(f"the controller set {name} = {as_float:g} at t = {t:.6g} s; |value| <= "
                             f"{MAX_MAGNITUDE:g} is required")
        out.append(as_float)
    return out


def _output_times(samples: np.ndarray, t_end: float, dt, t_eval) -> np.ndarray:
    """The output times [s]: ``t_eval`` (checked, a copy), the grid of spacing ``dt``, or the
    samples."""
    if t_eval is not None:
        if dt is not None:
            raise ValueError("give `dt` or `t_eval`, not both")
        return output_times(t_eval, t_end)
    if dt is not None:
        return output_grid(t_end, dt)
    return samples


def _check_arguments(model, controller, period, t_end, rtol, max_order, max_steps_per_sample, max_step, x0,
                     constraint_tol):
    """Every argument the C would refuse, refused before the controller first acts (it may
    keep state, or drive hardware)."""
    if not (isinstance(period, Real) and period > 0 and math.isfinite(period)):
        raise ValueError(f"`period` must be a finite number > 0 [s], got {period!r}")
    if not (isinstance(t_end, Real) and t_end > 0 and math.isfinite(t_end)):
        raise ValueError(f"`t_end` must be a finite number > 0 [s], got {t_end!r}")
    if not callable(controller):
        raise TypeError(f"`controller` must be callable as controller(t, state), got {type(controller).__name__}")
    if not model.inputs:
        raise ValueError(f"model '{model.name}' has no driver inputs (no motors): nothing for a controller to set")
    if t_end / period > MAX_SAMPLES:
        raise ValueError(f"t_end / period = {t_end / period:.3g} samples; at most {MAX_SAMPLES}")
    if not (isinstance(rtol, Real) and 0 < rtol < 1):
        raise ValueError(f"`rtol` must be a number in (0, 1), got {rtol!r}")
    if not (isinstance(max_order, Integral) and not isinstance(max_order, bool) and 1 <= max_order <= 5):
        raise ValueError(f"`max_order` must be a whole number in 1..5, got {max_order!r}")
    if not (isinstance(max_steps_per_sample, Integral) and not isinstance(max_steps_per_sample, bool)
            and 0 < max_steps_per_sample <= MAX_STEPS_LIMIT):
        raise ValueError(f"`max_steps_per_sample` must be a whole number in 1..{MAX_STEPS_LIMIT}, got "
                         f"{max_steps_per_sample!r}")
    if not (isinstance(constraint_tol, Real) and constraint_tol >= 0 and math.isfinite(constraint_tol)):
        raise ValueError(f"`constraint_tol` must be a finite number >= 0 (0: off), got {constraint_tol!r}")
    if not (isinstance(max_step, Real) and max_step >= 0 and math.isfinite(max_step)):
        raise ValueError(f"`max_step` must be a finite number >= 0 [s] (0: no limit), got {max_step!r}")
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"`x0` must be finite, got {list(np.asarray(x0, dtype=float))}")


def run_closed_loop(lib, model, p, x0, controller, period: float, t_end: float, *, dt: float | None = None,
                    t_eval=None, rtol: float, atol, max_step: float, max_order: int, max_steps_per_sample: int,
                    constraint_tol: float) -> Result:
    """Simulate ``model`` (compiled as ``lib``, a :class:`~emdyn.runtime.binding.Library`)
    from the state ``x0`` with parameters ``p`` under a sampled controller; the arguments
    are those of :meth:`emdyn.sim.simulator.Simulator.closed_loop`, which checks ``x0``."""
    _check_arguments(model, controller, period, t_end, rtol, max_order, max_steps_per_sample, max_step, x0,
                     constraint_tol)
    input_names = tuple(i.name for i in model.inputs)
    samples = sample_times(float(t_end), float(period))
    t_out = _output_times(samples, t_end, dt, t_eval)
    samples[-1] = max(samples[-1], t_out[-1])  # a t_eval past t_end by round-off: run to it, as simulate()
    x = np.array(x0, dtype=float)
    nx = len(x)
    atol_v = per_state(atol, nx)
    if not np.all(np.isfinite(atol_v) & (atol_v > 0)):
        raise ValueError(f"`atol` must be finite and > 0 for every state, got {atol!r}")
    atol_info = tuple(atol_v.tolist())
    index = {name: i for i, name in enumerate(model.state_names)}
    xd = np.zeros(nx)
    options = IntegratorOptions(rtol=rtol, atol=atol_v, h_max=max_step, max_order=max_order,
                                max_steps=max_steps_per_sample, constraint_tol=constraint_tol, order_wait=True)
    inputs = HeldInputs(len(input_names))
    # the output rows and the held inputs, allocated once: memory in proportion to the
    # result, not a list of small arrays per sample
    x_rows, xd_rows = np.empty((len(t_out), nx)), np.empty((len(t_out), nx))
    held = np.empty((len(samples) - 1, len(input_names)))  # one row per sample interval
    n_held = 0
    stats = dict.fromkeys(SUMMED_STATS, 0)
    stats.update(t_reached=float(samples[0]), h_last=0.0, order_last=0)  # as a run that took no step
    model_seconds = total_seconds = 0.0
    failure = None
    sample = 0  # 1-based number of the sample being run
    j = rows = 0  # next output time, output rows written
    for k in range(len(samples) - 1):
        t0, t1 = float(samples[k]), float(samples[k + 1])
        sample = k + 1
        try:
            command = controller(t0, StateView(x.copy(), index))
        except Exception as exc:  # the user's code: kept as the cause, with the run so far
            failure = (t0, CONTROLLER_FAILED, f"the controller raised {type(exc).__name__}: {exc}", exc)
            break
        try:
            u = _held_values(command, input_names, t0)
        except ValueError as exc:
            failure = (t0, CONTROLLER_FAILED, str(exc), None)
            break
        held[n_held] = u
        n_held += 1
        inputs.hold(u)
        # output times of this interval: (t0, t1] (and t = 0 in the first), then t1 itself,
        # which gives the state the next sample reads
        j_end = int(np.searchsorted(t_out, t1, side="right"))
        seg_t = t_out[j:j_end]
        wanted = len(seg_t)
        if wanted == 0 or seg_t[-1] != t1:
            seg_t = np.append(seg_t, t1)
        run = lib.run(p=p, signals=inputs, t0=t0, x0=x, xd0=xd, t_out=seg_t, tstops=(), options=options)
        for name in SUMMED_STATS:
            stats[name] += run.stats[name]
        for name in ("t_reached", "h_last", "order_last"):
            stats[name] = run.stats[name]
        model_seconds += run.model_seconds
        total_seconds += run.total_seconds
        n = min(run.n_done, wanted)
        x_rows[j:j + n] = run.trajectory[0, :n]
        xd_rows[j:j + n] = run.trajectory[1, :n]
        rows = j + n
        if run.status == BAD_INPUT:  # an argument the C refused (rtol = 0...): the first run tells
            raise ValueError(f"closed-loop simulation of '{model.name}' not started: {run.message}")
        if run.status != 0:
            status = STATUS_NAMES[run.status] if 0 <= run.status < len(STATUS_NAMES) else str(run.status)
            failure = (run.stats["t_reached"], status, f"{status}: {run.message}", None)
            break
        x = run.trajectory[0, len(seg_t) - 1].copy()
        xd = run.trajectory[1, len(seg_t) - 1].copy()
        j = j_end
    stats["restarts"] += max(n_held - 1, 0)  # every sample after the first restarts the integrator

    status, message = ("BDF_SUCCESS", f"success: {_count(n_held, 'sample')}") if failure is None else failure[1:3]
    info = SolverInfo.of_run(status, message, float(rtol), atol_info, stats, model_seconds, total_seconds)
    result = _result(lib, model, p, (t_out[:rows], x_rows[:rows], xd_rows[:rows]), held[:n_held], samples, info,
                     failure is None, rtol, atol_v)
    if failure is not None:
        t_fail, _, reason, cause = failure
        raise SimulationError(f"closed-loop simulation of '{model.name}' failed at t = {t_fail:.6g} s "
                              f"(sample {sample} of {len(samples) - 1}): {reason} "
                              f"({len(result.t)} of {len(t_out)} output times computed; the partial result is "
                              f"attached as .result)", t=t_fail, reason=reason, result=result) from cause
    return result


def _result(lib, model, p, blocks, held, samples, info, complete: bool, rtol, atol_v) -> Result:
    """The Result of the samples run: the output rows of every interval, and outputs computed
    on first read with each input as the step signal of its held values."""
    t_done, x_done, xd_done = blocks
    sample_t = samples[:len(held)]
    ny = len(model.output_names)

    groups = model.dae.output_groups

    @functools.cache
    def signals():  # the step tables, made on the first read of an output and kept for the other groups
        return [sig.step(sample_t, held[:, i], initial=held[0, i]) if len(held) else sig.constant(0.0)
                for i in range(len(model.inputs))]

    def outputs(group=-1):  # on the first read of an output (Result.y), or of one group's
        width = ny if group < 0 else groups[group][1] - groups[group][0]
        return lib.outputs(p=p, signals=signals(), t0=0.0, tstops=sample_t[1:], t=t_done, x=x_done, xd=xd_done,
                           ny=width, rtol=rtol, atol=atol_v, group=group)

    return Result(model.name, model.spec.mode, t_done, model.state_names, x_done, xd_done, model.output_names,
                  model.output_units, outputs, info, complete=complete,
                  driven_joints=tuple(m.joint for m in model.spec.motors), states_exact=not model.has_loops,
                  output_groups=groups)
