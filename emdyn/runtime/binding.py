"""The one binding of the C runtime: its entry points through ctypes (simulate.h).

One call per simulation: :meth:`Library.run` fills numpy arrays through
``emdyn_simulate_ex``; :meth:`Library.outputs` evaluates the named outputs at the states
of a run afterwards (``emdyn_outputs``), so a caller pays for them only when it reads them.
The structs are built from the headers themselves (:mod:`emdyn.runtime.headers`), and a
loaded library's ``sizeof`` of each is checked against them.
"""

from __future__ import annotations

import ctypes as C
import numbers
import signal
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from emdyn.errors import CompileError
from emdyn.runtime.headers import runtime_declarations
from emdyn.runtime.signal_code import encode

_H = runtime_declarations()
#: Status names of bdf_solve by value, and what each means (BDF_STATUS_LIST of bdf.h).
STATUS_NAMES = tuple(name for name, _, _ in _H.x_list("BDF_STATUS_LIST"))
STATUS_MESSAGES = tuple(message for _, _, message in _H.x_list("BDF_STATUS_LIST"))
if tuple(value for _, value, _ in _H.x_list("BDF_STATUS_LIST")) != tuple(range(len(STATUS_NAMES))):
    raise ImportError("bdf.h's BDF_STATUS_LIST must number the statuses 0, 1, 2, ... in order")
MSG_LEN = 1024

#: The structs the binding fills and reads, as bdf.h, signals.h and simulate.h declare them
#: (every pointer a ``c_void_p``: they are set from raw addresses).
BdfOptions = _H.ctypes_struct("bdf_options")
BdfStats = _H.ctypes_struct("bdf_stats")
Signal = _H.ctypes_struct("emdyn_signal")
Hooks = _H.ctypes_struct("emdyn_hooks")

#: emdyn_progress_fn (simulate.h): nonzero stops the run.
PROGRESS_FN = C.CFUNCTYPE(C.c_int, C.c_void_p, C.c_double)


def per_state(atol, nx: int) -> np.ndarray:
    """A scalar or per-state tolerance as a fresh array of ``nx`` doubles (the C reads it)."""
    if np.ndim(atol) == 0:
        return np.full(nx, atol, dtype=float)
    return np.array(atol, dtype=float).reshape(nx)


def _array(values, ctype):
    arr = (ctype * max(len(values), 1))(*values)
    return arr


class EncodedSignals:
    """Signals as C structs, with their data kept alive as long as this object.

    ``values[i]`` is signal i's C array of table values (the C reads it at every
    evaluation: writing into it changes the signal for the next run)."""

    def __init__(self, signals):
        self._keep = []
        self.structs = []
        self.values = []
        for sig in signals:
            d = encode(sig)
            arrays = {"times": _array(d["times"], C.c_double), "values": _array(d["values"], C.c_double),
                      "ops": _array(d["ops"], C.c_int), "consts": _array(d["consts"], C.c_double)}
            fields = {**d, **{name: C.addressof(a) for name, a in arrays.items()}}
            self._keep += [arrays["times"], arrays["ops"], arrays["consts"]]
            self.values.append(arrays["values"])
            self.structs.append(Signal(**fields))
        self.pointers = (C.c_void_p * max(len(self.structs), 1))(*[C.addressof(s) for s in self.structs])
        self.address = C.addressof(self.pointers)


#: Field names of BdfStats, the keys of ``RunOutput.stats``.
STAT_NAMES = _H.struct("bdf_stats").names


#: The byte layouts of BdfOptions, BdfStats and Hooks, from the headers: one ``pack_into``
#: fills a struct with a single C call, much cheaper than setting its fields one by one
#: (benchmarks/README.md, "Design measurements: Python overhead of a simulation").
_OPTIONS_LAYOUT = _H.layout("bdf_options")
_STATS_LAYOUT = _H.layout("bdf_stats")
_HOOKS_LAYOUT = _H.layout("emdyn_hooks")


def address(arr: np.ndarray) -> int:
    """The data address of a C-contiguous array (0 for an empty one).

    Through the buffer protocol when the array is writable: ``ctypes.c_char.from_buffer``
    costs a fraction of ``ndarray.ctypes.data`` or ``__array_interface__`` once other work
    has evicted the caches (benchmarks/README.md, "Design measurements: Python overhead of
    a simulation").
    """
    try:
        return C.addressof(C.c_char.from_buffer(arr))
    except TypeError:  # read-only
        return arr.__array_interface__["data"][0]
    except ValueError:  # empty: no data to point at
        return 0


class PinnedArray(NamedTuple):
    """A private read-only copy of some doubles and its data address, taken once.

    For arrays the caller owns and keeps for many runs (a Simulator's nominal parameters
    and input breakpoints): :meth:`Library.run` then skips taking the address, which is
    not free once other work has evicted the caches (benchmarks/README.md, "Design
    measurements: Python overhead of a simulation"). Addresses of a user's arrays are
    taken afresh on every call: ``ndarray.resize`` can move their data without any other
    change to see.
    """

    array: np.ndarray
    address: int


def pinned(values) -> PinnedArray:
    """``values`` as a :class:`PinnedArray` (a contiguous, read-only float copy)."""
    arr = np.array(values, dtype=float).ravel()
    addr = address(arr)
    arr.flags.writeable = False  # after taking the address: from_buffer needs a writable one
    return PinnedArray(arr, addr)


def _with_address(values) -> tuple:
    """``(array, address)`` of ``values`` as contiguous doubles (a PinnedArray as it is)."""
    if type(values) is PinnedArray:
        return values
    arr = np.ascontiguousarray(values, dtype=float)
    return arr, address(arr)


#: Integer options and their C types (bdf_options): the range a value must fit.
_INTEGER_OPTIONS = {"max_order": C.c_int, "max_steps": C.c_long}
#: The largest step budget bdf_options.max_steps (a C long) holds.
MAX_STEPS_LIMIT = 2 ** (8 * C.sizeof(C.c_long) - 1) - 1


def _option_error(**values) -> Exception:
    """The error for the option that ``struct.pack_into`` refused (named as
    ``simulate()`` names it): only called once packing has failed."""
    for name, value in values.items():
        ctype = _INTEGER_OPTIONS.get(name)
        if ctype is not None:
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                return TypeError(f"`{name}` must be an integer, got {value!r}")
            limit = 2 ** (8 * C.sizeof(ctype) - 1) - 1
            if not -limit - 1 <= value <= limit:
                return ValueError(f"`{name}` = {value} is out of range (at most {limit})")
        elif not isinstance(value, numbers.Real):
            return TypeError(f"`{name}` must be a number, got {value!r}")
    return ValueError(f"invalid integrator options {values}")


def _plain(values):
    """The array of a PinnedArray, anything else as it is."""
    return values.array if type(values) is PinnedArray else values


class _CallFrame:
    """The C structs of one :meth:`Library.run`, made once per thread and refilled.

    Holds the option, statistics and hook structs, the (3, nx) block of initial state,
    derivative guess and absolute tolerances, and their addresses. A progress callback that
    simulates again gets a frame of its own (``busy``).
    """

    __slots__ = ("opt", "stats", "n_done", "msg", "hooks", "busy", "state", "addr", "progress", "raised",
                 "callback", "callback_addr")

    def __init__(self, nx: int):
        self.opt = BdfOptions()
        self.stats = BdfStats()
        self.n_done = C.c_int(0)
        self.msg = C.create_string_buffer(MSG_LEN)
        self.hooks = Hooks()
        self.busy = False
        self.state = np.zeros((3, nx))  # x0 (the C writes the state reached), xd0, atol
        self.progress = None  # the Python progress function of the running call
        self.raised = None  # what it raised: re-raised after the C returns
        # one C callback for the frame's life: making a CFUNCTYPE is costly when the caches
        # are cold (benchmarks/README.md, "Design measurements: Python overhead of a
        # simulation")
        self.callback = PROGRESS_FN(self._report)
        self.callback_addr = C.cast(self.callback, C.c_void_p).value
        self.addr = tuple(C.addressof(o) for o in (self.opt, self.stats, self.n_done, self.msg, self.hooks)) + (
            address(self.state),)

    def _report(self, _user, t: float) -> int:
        """The C progress callback: 1 stops the run, when the Python function raised
        (ctypes would only print the exception and go on)."""
        try:
            self.progress(t)
        except BaseException as exc:
            self.raised = exc
            return 1
        return 0


class RunOutput(NamedTuple):
    """Raw arrays of one C run."""

    status: int
    message: str
    n_done: int
    trajectory: np.ndarray  # (2, n_out, nx): the states, then their derivatives, at t_out
    y: np.ndarray | None  # None when the run was asked for no outputs
    stats: dict
    model_seconds: float
    total_seconds: float

    @property
    def x(self) -> np.ndarray:
        """The states at t_out, (n_out, nx); rows past ``n_done`` are not written."""
        return self.trajectory[0]

    @property
    def xd(self) -> np.ndarray:
        """Their time derivatives, (n_out, nx)."""
        return self.trajectory[1]


@dataclass(frozen=True)
class IntegratorOptions:
    """What a run asks of the integrator (the caller's part of ``bdf_options``, bdf.h).

    ``atol``: a scalar or one tolerance per state, in each state's unit; ``h_init``,
    ``h_max``, ``h_min`` [s], 0 = automatic; ``constraint_tol``: closure rows' tolerance,
    0 = the Newton tolerance; ``order_wait``: CVODE's rule for lowering the order.
    """

    rtol: float
    atol: object
    h_init: float = 0.0
    h_max: float = 0.0
    h_min: float = 0.0
    max_order: int = 5
    max_steps: int = 500000
    skip_init: bool = False
    constraint_tol: float = 0.0
    order_wait: bool = False


@dataclass(frozen=True)
class Instrumentation:
    """What a run reports while it runs (``emdyn_hooks``, simulate.h): wall time inside the
    generated code, and ``progress(t)`` after the step passing each ``progress_interval``
    [s] once the run has taken ``progress_after`` [s of wall time]."""

    measure_time: bool = False
    progress: Callable[[float], None] | None = None
    progress_interval: float = 0.0
    progress_after: float = 0.0


NO_INSTRUMENTATION = Instrumentation()


def _load(path: str) -> C.CDLL:
    """``ctypes.CDLL(path)``, or CompileError saying which library could not be loaded."""
    try:
        return C.CDLL(path)
    except OSError as exc:
        raise CompileError(f"cannot load the compiled library {path}: {exc}; build it again with "
                           f"rebuild='always'") from None


def _unload(lib: C.CDLL) -> None:
    """Close a library ctypes opened (the dynamic loader would otherwise hand back this
    very object when the same path is opened again, whatever file is there by then)."""
    import _ctypes  # ctypes' own C module: dlclose is not exported by ctypes itself

    _ctypes.dlclose(lib._handle)


class Library:
    """The runtime library and one model library: the descriptor and simulate entry point.

    The model library exports only the descriptor and its CasADi functions; the runtime
    calls them through the descriptor's function pointers.
    """

    def __init__(self, runtime_path, model_path, descriptor: str):
        self.path = str(runtime_path)
        self.model_path = str(model_path)
        self.lib = _load(self.path)
        try:
            self.model_lib = _load(self.model_path)
        except CompileError:
            _unload(self.lib)
            raise
        try:
            self._bind(descriptor)
        except (AttributeError, ValueError, CompileError) as exc:
            # not the libraries they should be (a foreign library in a cache entry whose
            # manifest was forged to match it): unloaded, so that a rebuild at the same path
            # is loaded afresh, not found already open
            _unload(self.model_lib)
            _unload(self.lib)
            if isinstance(exc, CompileError):
                raise
            raise CompileError(f"{self.path} and {self.model_path} are not an emdyn runtime and model library "
                               f"with descriptor {descriptor!r} ({exc}); build them again with rebuild='always'") \
                from None

    def _bind(self, descriptor: str) -> None:
        self.descriptor = C.addressof(C.c_byte.in_dll(self.model_lib, descriptor))
        # arrays travel as raw addresses (c_void_p): data_as(POINTER(c_double)) for every
        # array would be a sizeable part of a small simulation's Python side
        # (benchmarks/README.md, "Design measurements: Python overhead of a simulation")
        fn = self.lib.emdyn_simulate_ex
        fn.restype = C.c_int
        # the structs too, by address (see _CallFrame)
        fn.argtypes = [C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_double, C.c_void_p,
                       C.c_void_p, C.c_int, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p,
                       C.c_void_p, C.c_void_p, C.c_int, C.c_void_p]
        self._simulate = fn
        self._frames = threading.local()
        fn = self.lib.emdyn_outputs_group
        fn.restype = C.c_int
        fn.argtypes = [C.c_void_p, C.c_void_p, C.c_void_p, C.c_void_p, C.c_double, C.c_int, C.c_int, C.c_void_p,
                       C.c_void_p, C.c_void_p, C.c_void_p]
        self._outputs = fn
        self._encoded = ((), None)  # the last signals encoded, and their C structs
        self._check_abi()

    def encode(self, signals) -> EncodedSignals:
        """The C structs of ``signals`` (an :class:`EncodedSignals` as it is); the last
        encoding is reused while the same signal objects come again (signals are
        immutable), which saves encoding them on every run (benchmarks/README.md, "Design
        measurements: Python overhead of a simulation")."""
        if isinstance(signals, EncodedSignals):  # encoded by the caller (emdyn.sim.closed_loop.HeldInputs)
            return signals
        last, enc = self._encoded
        if enc is None or len(last) != len(signals) or any(a is not b for a, b in zip(last, signals)):
            enc = EncodedSignals(signals)
            self._encoded = (tuple(signals), enc)
        return enc

    def outputs(self, *, p, signals, t0, tstops, t, x, xd, ny, rtol, atol, group: int = -1) -> np.ndarray:
        """The outputs (len(t), ny) at the states ``x``, ``xd`` of a run started at ``t0``
        with the breakpoints ``tstops`` and tolerances ``rtol``, ``atol`` (those of the
        re-solve of loop multipliers, see simulate.c); rows where the output function fails
        are NaN. ``group`` >= 0: only that output group's ``ny`` columns
        (emdyn_model.output_groups)."""
        p = np.ascontiguousarray(_plain(p), dtype=float)
        t = np.ascontiguousarray(t, dtype=float)
        x = np.ascontiguousarray(x, dtype=float)
        xd = np.ascontiguousarray(xd, dtype=float)
        tstops = np.ascontiguousarray(_plain(tstops), dtype=float)
        nx = x.shape[1] if x.ndim == 2 else 0
        atol = per_state(atol, nx)
        opt = BdfOptions(rtol=float(rtol), atol=atol.ctypes.data, max_order=5, max_steps=1,
                         tstops=tstops.ctypes.data if len(tstops) else None, n_tstops=len(tstops))
        y = np.empty((len(t), ny))
        enc = self.encode(signals)
        failed = self._outputs(self.descriptor, p.ctypes.data, enc.address, C.addressof(opt), float(t0), int(group),
                               len(t), t.ctypes.data, x.ctypes.data, xd.ctypes.data, y.ctypes.data)
        if failed < 0:
            raise MemoryError("emdyn_outputs: out of memory allocating the model work space")
        return y

    def _check_abi(self) -> None:
        """The structs read from the headers must have the loaded library's sizes (a
        library built from other headers would make every call garbage)."""
        sizes = (C.c_int * 4)()
        self.lib.emdyn_abi_sizes(sizes)
        mine = (C.sizeof(BdfOptions), C.sizeof(BdfStats), C.sizeof(Signal), C.sizeof(Hooks))
        if tuple(sizes) != mine:
            raise CompileError(f"emdyn runtime ABI mismatch in {self.path}: C sizes {tuple(sizes)}, "
                               f"the headers read {mine}; rebuild with rebuild='always'")

    def _frame(self, nx: int) -> _CallFrame:
        """This thread's call frame, or a new one inside a progress callback of a run."""
        frame = getattr(self._frames, "frame", None)
        if frame is None or frame.busy or frame.state.shape[1] != nx:
            frame = _CallFrame(nx)
            self._frames.frame = frame
        return frame

    def run(self, *, p, signals, t0, x0, xd0, t_out, tstops, options: IntegratorOptions,
            ny: int = 0, outputs: bool = False, hooks: Instrumentation = None) -> RunOutput:
        """Integrate once in C (``emdyn_simulate_ex``; simulate.h has every argument's
        meaning): from ``t0`` and the state ``x0`` (``xd0`` a guess of its derivative) over
        the times ``t_out``, restarting at ``tstops``, with parameters ``p`` and input
        ``signals``. ``outputs=True`` evaluates the ``ny`` outputs in the run too (else
        ``RunOutput.y`` is None).

        Every line here runs once per simulation, and once the caches are cold (another
        method ran in between) each numpy or ctypes call in it costs microseconds: so the
        structs are packed in one call each and addresses are taken as few times as
        possible (see ``_CallFrame``, ``address``, ``PinnedArray``).
        """
        hooks = hooks or NO_INSTRUMENTATION
        progress = hooks.progress
        nx, n_out = len(x0), len(t_out)
        p, p_addr = _with_address(p)
        t_out, t_addr = _with_address(t_out)
        tstops, ts_addr = _with_address(tstops)
        frame = self._frame(nx)
        state = frame.state  # x, xd (in: initial values, out: the state reached), atol
        state[0], state[1], state[2] = x0, xd0, options.atol
        # the states and derivatives at t_out, in one block; not pre-filled: the C writes
        # every row up to n_done, and only those are used
        trajectory = np.empty((2, n_out, nx))
        tr_addr = address(trajectory)
        y_out = np.empty((n_out, ny)) if outputs else None
        opt_addr, stats_addr, nd_addr, msg_addr, hooks_addr, s_addr = frame.addr
        row = 8 * nx  # bytes (C doubles)
        try:
            _OPTIONS_LAYOUT.pack_into(frame.opt, {
                "rtol": options.rtol, "atol": s_addr + 2 * row, "h_init": options.h_init, "h_max": options.h_max,
                "h_min": options.h_min, "max_order": options.max_order, "fixed_order": 0, "fixed_step": 0.0,
                "max_steps": options.max_steps, "tstops": ts_addr, "n_tstops": len(tstops),
                "skip_init": int(options.skip_init), "constraint_tol": options.constraint_tol,
                "order_wait": int(options.order_wait)})
        except struct.error:
            raise _option_error(rtol=options.rtol, first_step=options.h_init, max_step=options.h_max,
                                min_step=options.h_min, max_order=options.max_order, max_steps=options.max_steps,
                                constraint_tol=options.constraint_tol) from None
        enc = self.encode(signals)
        # Ctrl-C: on the main thread the C catches SIGINT for the run's length (a flag read
        # after every step; Python's own handler would raise KeyboardInterrupt only at the
        # entry of a ctypes callback, before any try in it, where ctypes prints and drops
        # it), stops, and the Python handler is called below
        catch = int(threading.current_thread() is threading.main_thread())
        if progress:
            frame.progress = progress
        _HOOKS_LAYOUT.pack_into(frame.hooks, {
            "measure_time": int(hooks.measure_time), "model_seconds": 0.0, "total_seconds": 0.0,
            "progress": frame.callback_addr if progress else 0, "progress_user": 0,
            "progress_interval": hooks.progress_interval if progress else 0.0,
            "progress_after": hooks.progress_after if progress else 0.0, "catch_sigint": catch, "interrupted": 0})
        frame.busy = True
        try:
            status = self._simulate(self.descriptor, p_addr, enc.address, opt_addr, t0, s_addr, s_addr + row, n_out,
                                    t_addr, tr_addr, tr_addr + n_out * row, address(y_out) if outputs else None,
                                    nd_addr, stats_addr, msg_addr, MSG_LEN, hooks_addr)
        finally:
            frame.busy = False
            frame.progress = None
        if frame.raised is not None:  # (ctypes would only print it and go on)
            raised, frame.raised = frame.raised, None
            raise raised
        hooks = _HOOKS_LAYOUT.unpack(frame.hooks)
        model_seconds, total_seconds = hooks["model_seconds"], hooks["total_seconds"]
        if hooks["interrupted"]:
            handler = signal.getsignal(signal.SIGINT)
            if callable(handler):
                handler(signal.SIGINT, None)  # Python's default raises KeyboardInterrupt
            else:
                raise KeyboardInterrupt
        return RunOutput(status, frame.msg.value.decode("utf-8", "replace"), frame.n_done.value, trajectory, y_out,
                         _STATS_LAYOUT.unpack(frame.stats), model_seconds, total_seconds)
