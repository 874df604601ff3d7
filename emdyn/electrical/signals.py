"""Input signals, e.g. a motor driver's input voltage V_in(t) [V], as data.

A signal is a frozen dataclass that can be evaluated three ways which agree to
rounding: with numpy (:meth:`Signal.value`, vectorised over time), as a CasADi
expression of a symbolic time (:meth:`Signal.casadi`, for the optimal-input
transcription, :mod:`emdyn.optimization.transcription`), and in C by
``emdyn/runtime/signals.c`` from the plain data of
:func:`emdyn.runtime.signal_code.encode` (or the C text :mod:`emdyn.codegen.signals_c`
makes of it). A compiled model takes its inputs as the argument ``u``, which the C
runtime fills from those data during a simulation.

Two kinds exist:

* :class:`TableSignal` -- points ``(times[i], values[i])`` with linear
  interpolation or zero-order hold and constant extrapolation;
  :func:`constant` and :func:`step` build tables.
* :class:`ExpressionSignal` -- a formula in ``t`` parsed by
  :mod:`emdyn.spec.expressions`; :func:`sine` builds one.

One-sided values
----------------
``value(t, side=+1)`` is the right limit at a jump and ``side=-1`` the left
limit (``side=0``: the pointwise value). For an integration segment
``[tb_k, tb_k+1]`` between consecutive :meth:`Signal.breakpoints`, evaluate
toward the segment's interior: ``side=+1`` in its first half (the right limit
at its start) and ``side=-1`` in its second half (the left limit at its end),
as the C runtime does (``sim_input_side`` in ``emdyn/runtime/sim_impl.h``), so
the whole closed segment sees one smooth piece. Tables are exact; expressions
use a tiny time shift (see :mod:`emdyn.spec.expressions`), which is why the
side flips at the middle: with ``side=-1`` right after the start, the first
short steps after a restart would lie within the shift of the jump and see
the value from before it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from emdyn.spec import expressions as ex
from emdyn.spec.limits import MAX_MAGNITUDE

__all__ = [
    "Signal",
    "TableSignal",
    "ExpressionSignal",
    "constant",
    "step",
    "sine",
    "expression_to_casadi",
    "INTERPOLATION_NAMES",
]

#: How a table interpolates between its points: zero-order hold, or linear.
INTERPOLATION_NAMES = ("hold", "linear")


def _check_side(side) -> int:
    if side not in (-1, 0, 1):
        raise ValueError(f"side must be -1, 0 or +1, got {side!r}")
    return int(side)


def _in_window(times, window):
    if window is None:
        return tuple(times)
    t0, t1 = window
    return tuple(tb for tb in times if t0 <= tb <= t1)


class Signal:
    """Interface shared by all signals (time ``t`` in seconds)."""

    def value(self, t, side: int = 1):
        """Signal value(s) at ``t`` [s]; ``side`` +1/-1 picks the right/left limit."""
        raise NotImplementedError

    def casadi(self, t):
        """CasADi expression (SX or MX, like ``t``) of the signal at symbolic ``t``."""
        raise NotImplementedError

    def breakpoints(self, window=None) -> tuple:
        """Times [s] of value or slope discontinuities, sorted, within ``window``."""
        raise NotImplementedError

    def jumps(self, window=None) -> tuple:
        """Times [s] where the value itself is discontinuous, sorted, within ``window``: the
        times the integrator restarts at. A kink (a slope change: a linear table's points,
        abs(t - 1)) needs no restart; BDF's error control steps across it, so a measured input
        logged at 10 kHz is no restart every 0.1 ms."""
        raise NotImplementedError


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TableSignal(Signal):
    """Tabulated signal with constant extrapolation.

    Parameters
    ----------
    times : sequence of float
        Strictly increasing, finite sample times [s]; at least one.
    values : sequence of float
        Finite values at ``times`` (e.g. [V]), same length.
    interpolation : {"linear", "hold"}
        ``"linear"``: ``(1-w)*values[i] + w*values[i+1]`` on
        ``[times[i], times[i+1]]``; ``"hold"`` (zero-order hold):
        ``values[i]`` on ``[times[i], times[i+1])``.

    Raises
    ------
    ValueError
        For unequal lengths, no points, non-finite numbers, times not strictly
        increasing, or an unknown interpolation.
    """

    times: tuple
    values: tuple
    interpolation: str = "linear"
    _t: np.ndarray = field(init=False, repr=False, compare=False)
    _v: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name, data in (("times", self.times), ("values", self.values)):
            if np.ndim(data) > 1:  # (ravel() below would flatten a nested list into one table)
                raise ValueError(f"table {name} must be a flat sequence of numbers, got shape {np.shape(data)}")
        times = tuple(float(x) for x in np.asarray(self.times, dtype=float).ravel())
        values = tuple(float(x) for x in np.asarray(self.values, dtype=float).ravel())
        if self.interpolation not in INTERPOLATION_NAMES:
            raise ValueError(
                f"interpolation must be one of {list(INTERPOLATION_NAMES)}, got {self.interpolation!r}"
            )
        if len(times) != len(values):
            raise ValueError(f"table has {len(times)} times but {len(values)} values")
        if not times:
            raise ValueError("table needs at least one point")
        for name, data in (("times", times), ("values", values)):
            bad = [i for i, x in enumerate(data) if not math.isfinite(x)]
            if bad:
                raise ValueError(f"table {name}[{bad[0]}] is {data[bad[0]]!r}; all must be finite")
            big = [i for i, x in enumerate(data) if abs(x) > MAX_MAGNITUDE]
            if big:  # (interpolating across +-1e308 would overflow to NaN, silently)
                raise ValueError(f"table {name}[{big[0]}] is {data[big[0]]!r}; |value| <= {MAX_MAGNITUDE:g}, as in "
                                 f"a spec")
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise ValueError(
                    f"table times must be strictly increasing: times[{i}] = {times[i]!r} "
                    f"follows times[{i - 1}] = {times[i - 1]!r}"
                )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "_t", np.array(times))
        object.__setattr__(self, "_v", np.array(values))
        self._t.setflags(write=False)
        self._v.setflags(write=False)

    def value(self, t, side: int = 1):
        """Value(s) at ``t`` [s] (any shape); a float for scalar ``t``.

        ``side=-1`` at ``t == times[i]`` of a hold table gives ``values[i-1]``
        (the left limit); linear tables are continuous, so ``side`` does not
        matter. NaN times give NaN.
        """
        side = _check_side(side)
        tt = np.asarray(t, dtype=float)
        n = len(self.times)
        if self.interpolation == "hold":
            i = np.searchsorted(self._t, tt, side="left" if side < 0 else "right") - 1
            out = self._v[np.maximum(i, 0)]
        elif n == 1:
            out = np.full(tt.shape, self._v[0])
        else:
            i = np.clip(np.searchsorted(self._t, tt, side="right") - 1, 0, n - 2)
            with np.errstate(invalid="ignore"):
                w = (tt - self._t[i]) / (self._t[i + 1] - self._t[i])
                # (1-w)*a + w*b is exact at both nodes, unlike a + w*(b-a).
                inner = (1.0 - w) * self._v[i] + w * self._v[i + 1]
            out = np.where(tt <= self._t[0], self._v[0], np.where(tt >= self._t[-1], self._v[-1], inner))
        out = np.where(np.isnan(tt), np.nan, out)
        return float(out) if out.ndim == 0 else out

    def casadi(self, t):
        """Balanced ``if_else`` tree of the same formulas (right-continuous).

        Depth grows like log2(n); the expression size like n, which is fine for
        tables of thousands of points. Differentiable inside segments.
        """
        import casadi

        times, values = self.times, self.values
        n = len(times)
        if self.interpolation == "hold" or n == 1:
            pieces = list(values)
            bounds = list(times[1:])  # bounds[j-1] separates pieces[j-1] and pieces[j]
        else:
            pieces = [values[0]]
            for i in range(n - 1):
                w = (t - times[i]) / (times[i + 1] - times[i])
                pieces.append((1.0 - w) * values[i] + w * values[i + 1])
            pieces.append(values[-1])
            bounds = list(times)

        def build(lo: int, hi: int):
            if lo == hi:
                return pieces[lo]
            mid = (lo + hi + 1) // 2
            return casadi.if_else(t < bounds[mid - 1], build(lo, mid - 1), build(mid, hi))

        result = build(0, len(pieces) - 1)
        return result if not isinstance(result, float) else result + 0.0 * t

    def breakpoints(self, window=None) -> tuple:
        """Jumps (hold) or slope changes (linear), sorted; ``window=(t0, t1)`` filters [s]."""
        t, v = self.times, self.values
        n = len(t)
        if self.interpolation == "hold":
            found = [t[i] for i in range(1, n) if v[i] != v[i - 1]]
        else:
            # Slopes with the flat extrapolation on both ends.
            slopes = [0.0] + [(v[i + 1] - v[i]) / (t[i + 1] - t[i]) for i in range(n - 1)] + [0.0]
            found = [t[i] for i in range(n) if slopes[i] != slopes[i + 1]]
        return _in_window(found, window)

    def jumps(self, window=None) -> tuple:
        """A hold table's value changes; none for a linear one (it is continuous)."""
        if self.interpolation != "hold":
            return ()
        return self.breakpoints(window)


# ---------------------------------------------------------------------------
# Expressions
# ---------------------------------------------------------------------------

_CASADI_UNARY = {
    "sin": "sin",
    "cos": "cos",
    "tan": "tan",
    "asin": "asin",
    "acos": "acos",
    "atan": "atan",
    "sinh": "sinh",
    "cosh": "cosh",
    "tanh": "tanh",
    "exp": "exp",
    "log": "log",
    "log10": "log10",
    "sqrt": "sqrt",
    "abs": "fabs",
    "sign": "sign",
    "floor": "floor",
    "ceil": "ceil",
}
_CASADI_BINARY = {"atan2": "atan2", "min": "fmin", "max": "fmax"}


def _casadi_step(casadi, x):
    """Heaviside step 0/1 that keeps NaN, like the numpy and C versions."""
    return casadi.if_else(x >= 0, 1.0, casadi.if_else(x < 0, 0.0, x))


def expression_to_casadi(expr: ex.Expr, t):
    """Translate an AST to a CasADi expression of ``t`` (SX or MX).

    Sub-expressions without ``t`` are folded with numpy first, so constants
    are bit-identical to :func:`emdyn.spec.expressions.evaluate`. CasADi then
    simplifies the rest symbolically, which can differ where a value is not
    finite: t/t is 1 at t = 0 (NaN in numpy and C), 0*log(t) is 0, sqrt(t)^2 is t
    at t < 0 (the optimiser's fixed inputs and reference signals are built so).
    """
    import casadi

    def conv(node):
        if ex._is_constant(node):
            return float(ex.evaluate(node, 0.0))
        if isinstance(node, ex.Var):
            return t
        if isinstance(node, ex.Neg):
            return -conv(node.arg)
        if isinstance(node, ex.Bin):
            a, b = conv(node.left), conv(node.right)
            if node.op == "+":
                return a + b
            if node.op == "-":
                return a - b
            if node.op == "*":
                return a * b
            if node.op == "/":
                return a / b
            return a**b
        args = [conv(a) for a in node.args]
        if node.name == "step":
            return _casadi_step(casadi, args[0])
        if node.name == "pow":
            return args[0] ** args[1]
        if node.name in _CASADI_BINARY:
            return getattr(casadi, _CASADI_BINARY[node.name])(*args)
        return getattr(casadi, _CASADI_UNARY[node.name])(args[0])

    result = conv(expr)
    # A constant expression still has to be a CasADi object of t's type.
    return result + 0.0 * t if isinstance(result, float) else result


@dataclass(frozen=True)
class ExpressionSignal(Signal):
    """Signal given by a formula in ``t`` [s], e.g. ``"12*sin(2*pi*5*t)"``.

    Parameters
    ----------
    text : str
        Expression in the grammar of :mod:`emdyn.spec.expressions`.

    Raises
    ------
    emdyn.errors.ExpressionError
        If ``text`` does not parse.
    """

    text: str
    expr: ex.Expr = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "expr", ex.parse_expression(self.text))

    @classmethod
    def from_expr(cls, expr: ex.Expr) -> ExpressionSignal:
        """Signal of an AST (printed and re-parsed, so ``text`` is always set)."""
        return cls(ex.format_expression(expr))

    def value(self, t, side: int = 1):
        """Value(s) at ``t`` [s]; piecewise-constant parts use the ``side`` limit."""
        return ex.evaluate(self.expr, t, _check_side(side))

    def casadi(self, t):
        """CasADi expression of the pointwise value, ``value(t, side=0)``: at a jump
        ``step`` and ``floor`` take the right limit, ``ceil`` the left one and ``sign``
        is 0."""
        return expression_to_casadi(self.expr, t)

    def breakpoints(self, window=None) -> tuple:
        """Static jumps and kinks of the formula [s], sorted.

        See :func:`emdyn.spec.expressions.discontinuities` and
        :func:`~emdyn.spec.expressions.kinks`: only affine arguments of
        step/sign/abs/min/max are found; floor/ceil jumps only with ``window``.
        """
        found = set(ex.discontinuities(self.expr, window)) | set(ex.kinks(self.expr))
        return _in_window(sorted(found), window)

    def jumps(self, window=None) -> tuple:
        """The formula's static jumps [s] (step, sign, floor, ceil of affine arguments)."""
        return _in_window(sorted(set(ex.discontinuities(self.expr, window))), window)


# ---------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------


def constant(v: float) -> TableSignal:
    """Constant signal ``v`` (a one-point hold table)."""
    return TableSignal((0.0,), (float(v),), "hold")


def step(times, levels, initial: float = 0.0) -> TableSignal:
    """Piecewise-constant signal: ``levels[i]`` holds from ``times[i]`` [s] on.

    Before ``times[0]`` the signal is ``initial``. Returns a hold table.
    """
    times = [float(x) for x in np.asarray(times, dtype=float).ravel()]
    levels = [float(x) for x in np.asarray(levels, dtype=float).ravel()]
    if len(times) != len(levels):
        raise ValueError(f"step has {len(times)} times but {len(levels)} levels")
    if times and not (math.isfinite(times[0]) and abs(times[0]) <= MAX_MAGNITUDE):
        # (checked before the lead point below, which would overflow to -inf first)
        raise ValueError(f"table times[0] is {times[0]!r}; |value| <= {MAX_MAGNITUDE:g}, as in a spec")
    if not times:
        return constant(initial)
    if float(initial) != levels[0]:
        # Hold tables extrapolate values[0] backwards, so 'initial' needs its
        # own point strictly before times[0]; where exactly does not matter.
        lead = times[0] - max(1.0, abs(times[0]))
        times, levels = [lead, *times], [float(initial), *levels]
    return TableSignal(tuple(times), tuple(levels), "hold")


_SINE_KINDS = ("sin", "cos")


def sine(
    amplitude: float,
    frequency_hz: float,
    phase_rad: float = 0.0,
    offset: float = 0.0,
    kind: str = "sin",
) -> ExpressionSignal:
    """``amplitude*sin(2*pi*frequency_hz*t + phase_rad) + offset`` (or ``cos``).

    Parameters
    ----------
    amplitude : float
        Peak value (e.g. [V]).
    frequency_hz : float
        Frequency [Hz].
    phase_rad : float, optional
        Phase [rad].
    offset : float, optional
        Constant added (e.g. [V]).
    kind : {"sin", "cos"}
    """
    if kind not in _SINE_KINDS:
        raise ValueError(f"kind must be 'sin' or 'cos', got {kind!r}")
    numbers = {"amplitude": amplitude, "frequency_hz": frequency_hz, "phase_rad": phase_rad, "offset": offset}
    for name, number in numbers.items():
        if not math.isfinite(float(number)) or abs(float(number)) > MAX_MAGNITUDE:
            raise ValueError(f"sine {name} must be a finite number within {MAX_MAGNITUDE:g}, got {number!r}")
    argument = ex.Bin("*", ex.Bin("*", ex.Bin("*", ex.Num(2.0), ex.Num(math.pi)), ex.Num(frequency_hz)), ex.Var())
    if float(phase_rad) != 0.0:
        argument = ex.Bin("+", argument, ex.Num(phase_rad))
    expr = ex.Bin("*", ex.Num(amplitude), ex.Call(kind, (argument,)))
    if float(offset) != 0.0:
        expr = ex.Bin("+", expr, ex.Num(offset))
    return ExpressionSignal.from_expr(expr)
