"""Tests of emdyn.electrical.signals and the C runtime emdyn/runtime/signals.c.

The C file is compiled once per session with a tiny harness into a shared
library and called through ctypes; numpy, CasADi (SX and MX) and C must agree
to 1e-14 relative.
"""

import ctypes
import math
import random
import re
import shutil
import subprocess
from pathlib import Path

import casadi
import numpy as np
import pytest

import emdyn.runtime
from emdyn.codegen.signals_c import signal_to_c as to_c
from emdyn.electrical import signals as sg
from emdyn.electrical.signals import ExpressionSignal, TableSignal, constant, sine, step
from emdyn.errors import ExpressionError
from emdyn.runtime import signal_code as sc
from emdyn.runtime.binding import Signal as CSignal
from emdyn.runtime.signal_code import encode
from emdyn.spec import expressions as ex

RUNTIME = Path(emdyn.runtime.__file__).parent
CC = shutil.which("cc")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
RTOL = 1e-14

HARNESS = r"""
#include <stddef.h>
#include "signals.h"

void emdyn_test_eval_many(const emdyn_signal *s, const double *t, int n, int side,
                          double *out, double *stack)
{
    int i;
    for (i = 0; i < n; i++)
        out[i] = emdyn_signal_eval(s, t[i], side, stack);
}

size_t emdyn_test_layout(int field)
{
    switch (field) {
    case 0: return sizeof(emdyn_signal);
    case 1: return offsetof(emdyn_signal, kind);
    case 2: return offsetof(emdyn_signal, interpolation);
    case 3: return offsetof(emdyn_signal, n_points);
    case 4: return offsetof(emdyn_signal, times);
    case 5: return offsetof(emdyn_signal, values);
    case 6: return offsetof(emdyn_signal, n_ops);
    case 7: return offsetof(emdyn_signal, ops);
    case 8: return offsetof(emdyn_signal, consts);
    case 9: return offsetof(emdyn_signal, max_stack);
    default: return 0;
    }
}
"""

_DOUBLES = ctypes.POINTER(ctypes.c_double)
_INTS = ctypes.POINTER(ctypes.c_int)


def _compile(directory: Path, sources, output: Path, extra=()):
    command = [CC, *CFLAGS, *extra, f"-I{RUNTIME}", str(RUNTIME / "signals.c"), *map(str, sources), "-o", str(output),
               "-lm"]
    result = subprocess.run(command, capture_output=True, text=True, cwd=directory)
    assert result.returncode == 0, result.stderr
    return output


@pytest.fixture(scope="session")
def clib(tmp_path_factory):
    if CC is None:
        pytest.skip("no C compiler 'cc'")
    directory = tmp_path_factory.mktemp("signals_c")
    harness = directory / "harness.c"
    harness.write_text(HARNESS)
    library = _compile(directory, [harness], directory / "libsignals_test.so", ["-fPIC", "-shared"])
    lib = ctypes.CDLL(str(library))
    lib.emdyn_test_eval_many.argtypes = [
        ctypes.POINTER(CSignal), _DOUBLES, ctypes.c_int, ctypes.c_int, _DOUBLES, _DOUBLES,
    ]
    lib.emdyn_test_eval_many.restype = None
    lib.emdyn_test_layout.argtypes = [ctypes.c_int]
    lib.emdyn_test_layout.restype = ctypes.c_size_t
    return lib


def c_struct(data):
    """ctypes struct for encode() data; returns it with the arrays it points to."""
    keep = {
        "times": (ctypes.c_double * max(1, len(data["times"])))(*data["times"]),
        "values": (ctypes.c_double * max(1, len(data["values"])))(*data["values"]),
        "ops": (ctypes.c_int * max(1, len(data["ops"])))(*data["ops"]),
        "consts": (ctypes.c_double * max(1, len(data["consts"])))(*data["consts"]),
    }
    s = CSignal(**{**data, **{name: ctypes.addressof(array) for name, array in keep.items()}})
    return s, keep


def c_eval_data(lib, data, t, side=1):
    t = np.ascontiguousarray(t, dtype=float).ravel()
    out = np.empty_like(t)
    stack = np.full(max(1, data["max_stack"]), np.nan)
    s, _keep = c_struct(data)
    lib.emdyn_test_eval_many(
        ctypes.byref(s), t.ctypes.data_as(_DOUBLES), len(t), side, out.ctypes.data_as(_DOUBLES),
        stack.ctypes.data_as(_DOUBLES),
    )
    return out


def c_eval(lib, signal, t, side=1):
    return c_eval_data(lib, encode(signal), t, side)


def casadi_eval(signal, t, symbol=casadi.SX):
    ts = symbol.sym("t")
    f = casadi.Function("f", [ts], [signal.casadi(ts)])
    return np.asarray(f(np.asarray(t, dtype=float).reshape(1, -1))).ravel()


def assert_agree(a, b, rtol=RTOL):
    np.testing.assert_allclose(a, b, rtol=rtol, atol=0.0, equal_nan=True)


def _magnitude(node, t):
    """Largest finite |intermediate value| per element: the scale of rounding error."""
    with np.errstate(all="ignore"):
        own = np.abs(np.broadcast_to(ex.evaluate(node, t), t.shape))
        own = np.where(np.isfinite(own), own, 0.0)
        children = []
        if isinstance(node, ex.Neg):
            children = [node.arg]
        elif isinstance(node, ex.Bin):
            children = [node.left, node.right]
        elif isinstance(node, ex.Call):
            children = list(node.args)
        for child in children:
            own = np.maximum(own, _magnitude(child, t))
    return own



def assert_agree_expr(actual, expr, t, reference):
    """``actual`` equals ``reference`` within 1e-14 of the computation's scale.

    numpy ships its own exp, log, tan, ... which differ from glibc's by an ulp;
    a later cancellation can expose that ulp of an intermediate value, so the
    bound is 1e-14 times the larger of |result| and the largest |intermediate|.
    Non-finite references must be matched exactly (NaN by NaN).
    """
    finite = np.isfinite(reference)
    scale = np.maximum(np.abs(np.where(finite, reference, 0.0)), _magnitude(expr, t))
    with np.errstate(invalid="ignore"):
        error = np.abs(actual - reference)
    bad = finite & ~(error <= RTOL * scale)
    assert not bad.any(), (t[bad][:3], actual[bad][:3], reference[bad][:3])
    assert (np.isnan(actual) == np.isnan(reference)).all()
    assert (actual[~finite & ~np.isnan(reference)] == reference[~finite & ~np.isnan(reference)]).all()


# ---------------------------------------------------------------------------
# C layout and plumbing
# ---------------------------------------------------------------------------


def test_struct_layout_matches_ctypes(clib):
    """The binding's emdyn_signal (read from signals.h) has the compiled offsets."""
    assert clib.emdyn_test_layout(0) == ctypes.sizeof(CSignal)
    for k, (name, _) in enumerate(CSignal._fields_, start=1):
        assert clib.emdyn_test_layout(k) == getattr(CSignal, name).offset, name


def test_kind_constants_match_header():
    text = (RUNTIME / "signals.h").read_text()
    found = {n: int(v) for n, v in re.findall(r"(EMDYN_(?:SIGNAL|INTERP)_\w+)\s*=\s*(\d+)", text)}
    assert found == {
        "EMDYN_SIGNAL_TABLE": sc.SIGNAL_TABLE,
        "EMDYN_SIGNAL_PROGRAM": sc.SIGNAL_PROGRAM,
        "EMDYN_INTERP_HOLD": sc.INTERPOLATIONS["hold"],
        "EMDYN_INTERP_LINEAR": sc.INTERPOLATIONS["linear"],
    }
    per_slot = int(re.search(r"#define\s+EMDYN_STACK_DOUBLES_PER_SLOT\s+(\d+)", text).group(1))
    assert per_slot == sc.STACK_DOUBLES_PER_SLOT


def test_malformed_programs_give_nan(clib):
    good = encode(ExpressionSignal("t + 1"))
    assert c_eval_data(clib, good, [2.0])[0] == 3.0
    for broken in (
        dict(good, ops=[99], n_ops=1),  # unknown opcode
        dict(good, max_stack=2),  # stack too small for two slots
        dict(good, ops=[sc.OPCODES["ADD"]], n_ops=1),  # stack underflow
        dict(good, ops=[sc.OPCODES["VAR"], sc.OPCODES["VAR"]], n_ops=2),  # leaves two values
        dict(good, ops=[sc.OPCODES["CONST"]], n_ops=1),  # missing operand
        dict(good, kind=7),
        dict(encode(TableSignal([0.0], [1.0])), n_points=0),
        dict(encode(TableSignal([0.0], [1.0])), interpolation=5),
    ):
        assert math.isnan(c_eval_data(clib, broken, [2.0])[0])


# ---------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "times, values, interpolation, message",
    [
        ([0, 1], [1], "linear", "2 times but 1 values"),
        ([], [], "linear", "at least one point"),
        ([0, 0], [1, 2], "hold", "strictly increasing"),
        ([1, 0], [1, 2], "hold", "strictly increasing"),
        ([0, math.nan], [1, 2], "hold", "finite"),
        ([0, 1], [1, math.inf], "linear", "finite"),
        ([0, 1], [1, 2], "cubic", "interpolation must be one of"),
    ],
)
def test_table_validation(times, values, interpolation, message):
    with pytest.raises(ValueError, match=message):
        TableSignal(times, values, interpolation)


def test_table_linear_values():
    s = TableSignal([0.0, 1.0, 3.0], [0.0, 2.0, 1.0], "linear")
    t = np.array([-5.0, 0.0, 0.5, 1.0, 2.0, 3.0, 9.0])
    np.testing.assert_array_equal(s.value(t), [0.0, 0.0, 1.0, 2.0, 1.5, 1.0, 1.0])
    np.testing.assert_array_equal(s.value(t, side=-1), s.value(t))
    assert math.isnan(s.value(math.nan))
    assert isinstance(s.value(0.5), float)
    assert s.value(np.zeros((2, 2))).shape == (2, 2)


def test_table_linear_exact_at_nodes():
    # (1-w)*a + w*b hits every node exactly, from either neighbouring segment.
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.1, 1.0, 50))
    values = rng.normal(size=50)
    s = TableSignal(times, values, "linear")
    np.testing.assert_array_equal(s.value(times, side=+1), values)
    np.testing.assert_array_equal(s.value(times, side=-1), values)


def test_table_hold_values_and_limits(clib):
    s = TableSignal([0.0, 1.0, 2.0], [5.0, -1.0, 3.0], "hold")
    t = np.array([-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 7.0])
    right = [5.0, 5.0, 5.0, -1.0, -1.0, 3.0, 3.0]
    left = [5.0, 5.0, 5.0, 5.0, -1.0, -1.0, 3.0]
    np.testing.assert_array_equal(s.value(t, side=+1), right)
    np.testing.assert_array_equal(s.value(t, side=-1), left)
    np.testing.assert_array_equal(s.value(t, side=0), right)
    np.testing.assert_array_equal(c_eval(clib, s, t, +1), right)
    np.testing.assert_array_equal(c_eval(clib, s, t, -1), left)
    np.testing.assert_array_equal(c_eval(clib, s, t, 0), right)
    assert math.isnan(c_eval(clib, s, [math.nan])[0])


def test_table_breakpoints():
    hold = TableSignal([0.0, 1.0, 2.0, 3.0], [1.0, 2.0, 2.0, 0.0], "hold")
    assert hold.breakpoints() == (1.0, 3.0)  # no jump where the level repeats
    linear = TableSignal([0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 1.0, 2.0, 2.0, 2.0], "linear")
    assert linear.breakpoints() == (0.0, 2.0)  # slope 0->1 at 0, 1->0 at 2
    assert TableSignal([0.0, 1.0], [3.0, 1.0]).breakpoints() == (0.0, 1.0)
    assert linear.breakpoints(window=(0.5, 5.0)) == (2.0,)
    assert constant(4.0).breakpoints() == ()
    # the integrator restarts at jumps only: a hold table's steps, none of a linear table
    assert hold.jumps() == (1.0, 3.0) and hold.jumps(window=(2.0, 5.0)) == (3.0,)
    assert linear.jumps() == ()


def test_table_is_hashable_and_frozen():
    a = TableSignal([0, 1], [2, 3])
    assert a == TableSignal((0.0, 1.0), (2.0, 3.0), "linear")
    assert hash(a) == hash(TableSignal([0, 1], [2, 3]))
    with pytest.raises(AttributeError):
        a.times = (1.0,)


def test_table_encode():
    assert encode(TableSignal([0, 1], [2, 3], "hold")) == {
        "kind": 0, "interpolation": 0, "n_points": 2, "times": [0.0, 1.0], "values": [2.0, 3.0],
        "n_ops": 0, "ops": [], "consts": [], "max_stack": 0,
    }


# ---------------------------------------------------------------------------
# Builders
# ---------------------------------------------------------------------------


def test_constant():
    c = constant(12.0)
    assert c.value(-3.0) == c.value(0.0) == c.value(1e9) == 12.0
    assert encode(c)["n_points"] == 1


def test_step_builder(clib):
    s = step([1.0, 2.0], [5.0, 3.0], initial=-1.0)
    t = np.array([0.0, 1.0, 1.5, 2.0, 3.0])
    np.testing.assert_array_equal(s.value(t), [-1.0, 5.0, 5.0, 3.0, 3.0])
    np.testing.assert_array_equal(s.value(t, side=-1), [-1.0, -1.0, 5.0, 5.0, 3.0])
    np.testing.assert_array_equal(c_eval(clib, s, t, -1), [-1.0, -1.0, 5.0, 5.0, 3.0])
    assert s.breakpoints() == (1.0, 2.0)
    assert step([0.5], [0.0]).breakpoints() == ()  # level equals the initial value
    assert step([], []).value(3.0) == 0.0
    assert step([1e20], [1.0]).value(0.0) == 0.0  # the lead point stays strictly earlier
    with pytest.raises(ValueError, match="levels"):
        step([1.0], [1.0, 2.0])


def test_sine_builder():
    s = sine(2.0, 5.0, phase_rad=-0.1, offset=1.5, kind="cos")
    t = np.linspace(0, 1, 101)
    np.testing.assert_allclose(s.value(t), 2.0 * np.cos(2 * np.pi * 5.0 * t - 0.1) + 1.5, rtol=1e-14, atol=1e-14)
    assert sine(1.0, 1.0).text == "1 * sin(2 * pi * 1 * t)"
    assert sine(3.0, 0.5).value(0.5) == pytest.approx(3.0, rel=1e-15)
    with pytest.raises(ValueError, match="kind"):
        sine(1.0, 1.0, kind="tan")
    with pytest.raises(ValueError, match="finite"):
        sine(1.0, math.nan)


def test_expression_signal_parse_errors_propagate():
    with pytest.raises(ExpressionError, match="did you mean 'cos'"):
        ExpressionSignal("cso(t)")


def test_expression_signal_equality_and_from_expr():
    a = ExpressionSignal("15*cos(pi*t)")
    assert a == ExpressionSignal("15*cos(pi*t)")
    b = ExpressionSignal.from_expr(a.expr)
    assert b.expr == a.expr


def test_expression_breakpoints():
    s = ExpressionSignal("step(t-1) - step(t-2) + abs(t - 0.5) + floor(t/4)")
    assert s.breakpoints() == (0.5, 1.0, 2.0)
    assert s.breakpoints(window=(0.0, 9.0)) == (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
    assert sine(1.0, 3.0).breakpoints() == ()
    assert s.jumps() == (1.0, 2.0)  # the steps; abs's kink at 0.5 is no restart
    assert s.jumps(window=(0.0, 9.0)) == (0.0, 1.0, 2.0, 4.0, 8.0)  # floor(t/4) jumps too


def test_expression_encode():
    data = encode(ExpressionSignal("2*t^2 - 1"))
    ops, consts, depth = sc.to_rpn(ex.parse_expression("2*t^2 - 1"))
    assert data["kind"] == sc.SIGNAL_PROGRAM
    assert (data["ops"], data["consts"], data["n_ops"]) == (list(ops), list(consts), len(ops))
    assert data["max_stack"] == sc.STACK_DOUBLES_PER_SLOT * depth
    assert data["n_points"] == 0


# ---------------------------------------------------------------------------
# Three-way agreement
# ---------------------------------------------------------------------------

AGREEMENT_EXPRESSIONS = [
    "15*cos(pi*t)",
    "2*t^2 - 1",
    "-t^2",
    "sin(2*pi*0.5*t + 0.1)",
    "step(t-1) - step(t-2)",
    "12*sin(2*pi*50*t) + 0.5",
    "atan2(t, 1.5) + pow(abs(t), 1.5) - t**3",
    "exp(-t/2) * log(2 + t) - log10(3 + t)",
    "min(t, 0.5) + max(2*t, -1) + abs(t - 0.3)",
    "floor(3*t) + ceil(t/2) + sign(t - 0.7)",
    "sqrt(abs(t)) * tanh(t) + sinh(t/3) - cosh(t/4)",
    "asin(t/5) + acos(t/6) + atan(t) + tan(t/3)",
    "e^(t/2) / (1 + t^2)",
    "24 * step(t - 0.01) * (1 - exp(-(t - 0.01)/0.002))",
    "(t - 1)^2^0.5",
    "7",
    "t",
]


@pytest.fixture(scope="module")
def sample_times():
    rng = np.random.default_rng(20240611)
    return np.concatenate([rng.uniform(-2.0, 4.0, 500), [0.0, 1.0, 2.0, 0.5, -1.0, 3.5]])


@pytest.mark.parametrize("text", AGREEMENT_EXPRESSIONS)
def test_expression_agreement(clib, sample_times, text):
    s = ExpressionSignal(text)
    t = sample_times
    reference = s.value(t, side=0)
    # CasADi rewrites some operations (t**3 -> t*sq(t), log10 -> c*log), so
    # it is not bit-identical either; the scale-relative bound covers that.
    for symbol in (casadi.SX, casadi.MX):
        assert_agree_expr(casadi_eval(s, t, symbol), s.expr, t, reference)
    for side in (-1, 0, 1):
        assert_agree_expr(c_eval(clib, s, t, side), s.expr, t, s.value(t, side=side))


def _tables():
    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(0.01, 0.3, 300)) - 1.0
    values = rng.normal(scale=10.0, size=300)
    return [
        TableSignal(times, values, "linear"),
        TableSignal(times, values, "hold"),
        TableSignal([0.0, 1.0, 2.5], [1.0, -3.0, 2.0], "linear"),
        TableSignal([0.0, 1.0, 2.5], [1.0, -3.0, 2.0], "hold"),
        TableSignal([0.5], [4.0], "linear"),
        constant(-2.0),
        step([0.1, 0.2, 0.3], [24.0, -24.0, 0.0]),
    ]


@pytest.mark.parametrize("table", _tables(), ids=lambda s: f"{s.interpolation}{len(s.times)}")
def test_table_agreement(clib, sample_times, table):
    t = np.concatenate([sample_times, table.times, [table.times[0] - 1.0, table.times[-1] + 1.0]])
    for side in (-1, 0, 1):
        np.testing.assert_array_equal(c_eval(clib, table, t, side), table.value(t, side=side))
    reference = table.value(t, side=+1)  # CasADi tables are right-continuous
    assert_agree(casadi_eval(table, t, casadi.SX), reference)
    assert_agree(casadi_eval(table, t, casadi.MX), reference)


def test_casadi_constant_keeps_symbol_type():
    for symbol in (casadi.SX, casadi.MX):
        t = symbol.sym("t")
        for signal in (constant(3.0), ExpressionSignal("2*pi")):
            expr = signal.casadi(t)
            assert isinstance(expr, symbol)
            assert float(casadi.Function("f", [t], [expr])(0.3)) == signal.value(0.3)


def test_casadi_derivatives():
    t = casadi.SX.sym("t")
    s = sine(2.0, 3.0, phase_rad=0.2)
    d = casadi.Function("d", [t], [casadi.jacobian(s.casadi(t), t)])
    assert float(d(0.1)) == pytest.approx(2.0 * 2 * np.pi * 3.0 * np.cos(2 * np.pi * 3.0 * 0.1 + 0.2), rel=1e-13)
    table = TableSignal([0.0, 1.0, 3.0], [0.0, 2.0, 1.0])
    dt = casadi.Function("dt", [t], [casadi.jacobian(table.casadi(t), t)])
    assert [float(dt(x)) for x in (-1.0, 0.5, 2.0, 4.0)] == pytest.approx([0.0, 2.0, -0.5, 0.0])


# ---------------------------------------------------------------------------
# One-sided limits in C
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, tb, left, right",
    [
        ("step(t - 0.5)", 0.5, 0.0, 1.0),
        ("step(t-1) - step(t-2)", 2.0, 1.0, 0.0),
        ("step(3*t - 0.3)", None, 0.0, 1.0),  # tb not exactly representable
        ("10*floor(t) + sign(t - 1)", 1.0, -1.0, 11.0),
        ("ceil(2*t)", 0.5, 1.0, 2.0),
        ("step(sin(pi*t))", 1.0, 1.0, 0.0),  # non-affine argument
        ("5 + 2*step(-t)", 0.0, 7.0, 5.0),
        ("t * step(t - 2)", 2.0, 0.0, 2.0),
    ],
)
def test_limits_at_breakpoints(clib, text, tb, left, right):
    s = ExpressionSignal(text)
    if tb is None:
        (tb,) = s.breakpoints()
    for side, expected in ((-1, left), (+1, right)):
        assert s.value(tb, side=side) == expected
        assert c_eval(clib, s, [tb], side)[0] == expected


def test_limits_hold_on_whole_segments(clib):
    # Between consecutive breakpoints, side=+1 at the start and side=-1 at the
    # end both see the segment's own level.
    s = ExpressionSignal("step(t-1) + 2*step(t-2) + 4*step(t-3)")
    tb = s.breakpoints()
    assert tb == (1.0, 2.0, 3.0)
    for k, (a, b) in enumerate(zip(tb[:-1], tb[1:])):
        level = float(2 ** (k + 1) - 1)
        assert s.value(a, +1) == s.value(b, -1) == level
        assert c_eval(clib, s, [a], +1)[0] == c_eval(clib, s, [b], -1)[0] == level


# ---------------------------------------------------------------------------
# C text emission
# ---------------------------------------------------------------------------


def test_to_c_compiles_and_runs(tmp_path):
    if CC is None:
        pytest.skip("no C compiler 'cc'")
    signals = {
        "vin": ExpressionSignal("24*step(t - 0.5) + 0.1*sin(2*pi*50*t)"),
        "tab": TableSignal([0.0, 1e-3, 0.25], [0.0, 1.5e-7, -3.0], "linear"),
        "zoh": step([1.0], [2.0], initial=-1.0),
    }
    times = [0.0, 0.5, 0.75, 1.0, 1e-4]
    lines = ["#include <stdio.h>", '#include "signals.h"']
    lines += [to_c(s, name) for name, s in signals.items()]
    lines.append("int main(void) {\n    double stack[64];\n    const double ts[] = {" + ", ".join(map(repr,
                                                                                                      times)) + "};")
    lines.append("    int i, side;\n    for (side = -1; side <= 1; side += 2) for (i = 0; i < 5; i++)")
    lines.append('        printf("%.17g %.17g %.17g\\n", ' + ", ".join(
        f"emdyn_signal_eval(&{name}, ts[i], side, stack)" for name in signals) + ");")
    lines.append("    return 0;\n}")
    source = tmp_path / "main.c"
    source.write_text("\n".join(lines) + "\n")
    program = _compile(tmp_path, [source], tmp_path / "main")
    output = subprocess.run([str(program)], capture_output=True, text=True, check=True).stdout.split()
    got = np.array(output, dtype=float).reshape(2, 5, 3)
    for k, side in enumerate((-1, 1)):
        for j, s in enumerate(signals.values()):
            assert_agree(got[k, :, j], s.value(np.array(times), side=side))
    with pytest.raises(ValueError, match="identifier"):
        to_c(constant(1.0), "not valid")


# ---------------------------------------------------------------------------
# Random expression trees
# ---------------------------------------------------------------------------

_UNARY = [name for name, fn in ex.FUNCTIONS.items() if fn.arity == 1]
_BINARY_CALLS = [name for name, fn in ex.FUNCTIONS.items() if fn.arity == 2]
_NICE_NUMBERS = [0.0, 0.5, 1.0, 2.0, 3.0, 10.0, math.pi, math.e, 1.5e-3, 0.1]


def random_tree(rng: random.Random, depth: int):
    """A random AST with non-negative constants (so printing round-trips exactly)."""
    if depth == 0 or rng.random() < 0.2:
        if rng.random() < 0.55:
            return ex.Var()
        return ex.Num(rng.choice(_NICE_NUMBERS) if rng.random() < 0.5 else round(rng.uniform(0, 4), 3))
    kind = rng.random()
    if kind < 0.1:
        return ex.Neg(random_tree(rng, depth - 1))
    if kind < 0.55:
        op = rng.choice("+-*/^" if rng.random() < 0.8 else "+-*")
        return ex.Bin(op, random_tree(rng, depth - 1), random_tree(rng, depth - 1))
    if kind < 0.85:
        return ex.Call(rng.choice(_UNARY), (random_tree(rng, depth - 1),))
    name = rng.choice(_BINARY_CALLS)
    return ex.Call(name, (random_tree(rng, depth - 1), random_tree(rng, depth - 1)))


N_RANDOM_TREES = 150


def test_random_trees_round_trip_and_agree(clib):
    rng = random.Random(12345)
    t = np.concatenate([np.random.default_rng(3).uniform(-3.0, 3.0, 64), [0.0, 1.0, -1.0, 0.5]])
    for _ in range(N_RANDOM_TREES):
        tree = random_tree(rng, rng.randint(1, 6))
        text = ex.format_expression(tree)
        parsed = ex.parse_expression(text)
        assert parsed == tree, text
        signal = ExpressionSignal(text)
        reference = ex.evaluate(tree, t)
        np.testing.assert_array_equal(signal.value(t, side=0), reference)
        assert_agree_expr(c_eval(clib, signal, t, 0), tree, t, reference)
        # CasADi simplifies e.g. t/t to 1 and x*0 to 0, so it is compared only
        # where numpy's value is finite.
        via_casadi = casadi_eval(signal, t)
        finite = np.isfinite(reference)
        assert_agree_expr(via_casadi[finite], tree, t[finite], reference[finite])
        for side in (-1, 1):
            side_ref = signal.value(t, side=side)
            side_c = c_eval(clib, signal, t, side)
            assert (np.isnan(side_c) == np.isnan(side_ref)).all(), text


@pytest.mark.parametrize("make, message", [
    (lambda: sg.TableSignal((-1e308, 1e308), (1.0, 2.0)), r"table times\[0\] is -1e\+308; \|value\| <= 1e\+50"),
    (lambda: sg.TableSignal((0.0, 1.0), (0.0, 1e60)), r"table values\[1\] is 1e\+60"),
    (lambda: sg.TableSignal([[0.0, 1.0], [2.0, 3.0]], [1.0, 2.0, 3.0, 4.0]),
     r"table times must be a flat sequence of numbers, got shape \(2, 2\)"),
    (lambda: sg.sine(1.0, 1e308), r"sine frequency_hz must be a finite number within 1e\+50"),
    (lambda: sg.step([-1.7e308], [1.0]), r"table times\[0\] is -1.7e\+308"),
])
def test_signals_beyond_any_mechanism_are_refused(make, message):
    """A table across +-1e308 interpolated to NaN, sine(1, 1e308) was NaN at t = 0, a step at
    -1.7e308 was refused as 'times[0] is -inf' (its lead point overflowed), a nested table
    was flattened (fuzzer): the spec's own limit of 1e50 and a flat table now hold here too."""
    with pytest.raises(ValueError, match=message):
        make()
