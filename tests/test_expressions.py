"""Tests of the safe expression language (emdyn.spec.expressions), numpy side.

The three-way numpy / CasADi / C agreement lives in test_signals.py, which
owns the compiled C fixture.
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest

import emdyn.runtime
from emdyn.errors import EmdynError, ExpressionError
from emdyn.runtime.signal_code import OPCODES as OP
from emdyn.runtime.signal_code import to_rpn
from emdyn.spec import expressions as ex
from emdyn.spec.expressions import (
    Bin,
    Call,
    Neg,
    Num,
    Var,
    discontinuities,
    evaluate,
    format_expression,
    kinks,
    parse_expression,
)

HEADER = Path(emdyn.runtime.__file__).parent / "signals.h"
T = Var()


def value(text, t):
    return evaluate(parse_expression(text), t)


# ---------------------------------------------------------------------------
# Typical inputs
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("15*cos(pi*t)", lambda t: 15 * np.cos(np.pi * t)),
        ("2*t^2 - 1", lambda t: 2 * t**2 - 1),
        ("-t^2", lambda t: -(t**2)),
        ("sin(2*pi*0.5*t + 0.1)", lambda t: np.sin(2 * np.pi * 0.5 * t + 0.1)),
        ("step(t-1) - step(t-2)", lambda t: ((t >= 1) & (t < 2)).astype(float)),
        ("1.5e-3 * t", lambda t: 1.5e-3 * t),
        ("atan2(t, 2) + pow(t, 3)", lambda t: np.arctan2(t, 2) + t**3),
        ("min(t, 1) + max(t, 2) * abs(t - 3)", lambda t: np.minimum(t, 1) + np.maximum(t, 2) * np.abs(t - 3)),
        ("exp(-t) * log(1 + t) / log10(10 + t)", lambda t: np.exp(-t) * np.log(1 + t) / np.log10(10 + t)),
        ("floor(t) + ceil(t) + sign(t - 1)", lambda t: np.floor(t) + np.ceil(t) + np.sign(t - 1)),
        ("sqrt(t) + tanh(t) + sinh(t) / cosh(t)", lambda t: np.sqrt(t) + np.tanh(t) + np.sinh(t) / np.cosh(t)),
        ("asin(t/4) + acos(t/4) + atan(t) + tan(t)",
         lambda t: np.arcsin(t / 4) + np.arccos(t / 4) + np.arctan(t) + np.tan(t)),
        ("e^t", lambda t: np.e**t),
    ],
)
def test_typical_inputs(text, expected):
    t = np.linspace(0.0, 3.0, 37)
    np.testing.assert_allclose(value(text, t), expected(t), rtol=1e-15, atol=1e-15)


def test_typical_asts():
    assert parse_expression("-t^2") == Neg(Bin("^", T, Num(2)))
    assert parse_expression("15*cos(pi*t)") == Bin("*", Num(15), Call("cos", (Bin("*", Num(math.pi), T),)))
    assert parse_expression("step(t-1) - step(t-2)") == Bin(
        "-", Call("step", (Bin("-", T, Num(1)),)), Call("step", (Bin("-", T, Num(2)),))
    )
    assert parse_expression("e") == Num(math.e)


def test_scalar_and_shapes():
    assert isinstance(value("t + 1", 2.0), float)
    assert value("t + 1", 2.0) == 3.0
    assert value("5", np.zeros((2, 3))).shape == (2, 3)  # constants broadcast
    assert value("5", np.zeros((2, 3)))[1, 2] == 5.0


def test_numbers():
    for text, number in [("1", 1.0), ("1.", 1.0), (".5", 0.5), ("1.5e-3", 1.5e-3), ("2E+2", 200.0), ("1e-400", 0.0)]:
        assert parse_expression(text) == Num(number)


def test_step_convention_and_nan():
    np.testing.assert_array_equal(value("step(t)", np.array([-1e-300, -0.0, 0.0, 2.0])), [0, 1, 1, 1])
    assert math.isnan(value("step(sqrt(t))", -1.0))  # NaN is not swallowed
    assert math.isnan(value("sqrt(t)", -1.0))  # no warning, no exception
    assert value("log(t)", 0.0) == -math.inf


# ---------------------------------------------------------------------------
# Precedence and associativity
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1 + 2 * 3", 7.0),
        ("(1 + 2) * 3", 9.0),
        ("10 - 4 - 3", 3.0),  # left-associative
        ("24 / 4 / 3", 2.0),
        ("2 ^ 3 ^ 2", 512.0),  # right-associative
        ("2 ** 3 ** 2", 512.0),
        ("(2 ^ 3) ^ 2", 64.0),
        ("-2 ^ 2", -4.0),  # -(2^2)
        ("(-2) ^ 2", 4.0),
        ("2 ^ -1", 0.5),
        ("2 ^ -1 ^ 2", 0.5),  # 2^(-(1^2))
        ("-2 * -3", 6.0),
        ("--2", 2.0),
        ("+-+2", -2.0),
        ("2 * 3 ^ 2", 18.0),
        ("-3 ^ 2 * 2", -18.0),
        ("1 - -1", 2.0),
        ("8 / 2 * 4", 16.0),
        ("2 ^ 2 ^ -1", 2**0.5),
        ("-t ^ 2 + 1", -3.0),
    ],
)
def test_precedence(text, expected):
    assert value(text, 2.0) == pytest.approx(expected, rel=1e-15)


def test_precedence_trees():
    assert parse_expression("2^3^2") == Bin("^", Num(2), Bin("^", Num(3), Num(2)))
    assert parse_expression("1-2-3") == Bin("-", Bin("-", Num(1), Num(2)), Num(3))
    assert parse_expression("-t*2") == Bin("*", Neg(T), Num(2))
    assert parse_expression("+t") == T
    assert parse_expression("t**2") == parse_expression("t^2")


# ---------------------------------------------------------------------------
# Rejections: message and 0-based column
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("__import__('os')", "unknown name '__import__'", 0),
        ("os.system('ls')", "attribute access ('.') is not allowed", 2),
        ("t.real", "attribute access ('.') is not allowed", 1),
        ("sin(t).real", "attribute access ('.') is not allowed", 6),
        ('"abc"', "string literals are not allowed", 0),
        ("t + 'a'", "string literals are not allowed", 4),
        ("1e999", "number '1e999' overflows to infinity", 0),
        ("t * 2e308", "number '2e308' overflows to infinity", 4),
        ("cso(t)", "unknown name 'cso'; did you mean 'cos'?", 0),
        ("sinn(t)", "unknown name 'sinn'; did you mean 'sin'?", 0),
        ("tt", "unknown name 'tt'; did you mean 't'?", 0),
        ("2 * x", "unknown name 'x'; valid names are abs, acos", 4),
        ("lambda t: t", "'lambda' is not allowed: only arithmetic in t", 0),
        ("import os", "'import' is not allowed", 0),
        ("t[0]", "subscripts ('[...]') are not allowed", 1),
        ("(t)[0]", "subscripts ('[...]') are not allowed", 3),
        ("[t]", "subscripts and lists ('[...]') are not allowed", 0),
        ("1, 2", "',' is only allowed between function arguments", 1),
        ("(1, 2)", "',' is only allowed between function arguments", 2),
        ("t = 1", "'=' is not allowed", 2),
        ("t == 1", "'=' is not allowed", 2),
        ("t; 1", "';' is not allowed", 1),
        ("", "empty expression", 0),
        ("   ", "empty expression", 0),
        ("t t", "unexpected 't' after a complete operand (missing operator?)", 2),
        ("2t", "unexpected 't' after a complete operand", 1),
        ("2 (t)", "unexpected '('; only function names can be called", 2),
        ("t)", "unmatched ')'", 1),
        ("(t", "missing ')' to close this '('", 0),
        ("sin(t", "missing ')' to close this '('", 3),
        ("t +", "expression ends where an operand was expected", 3),
        ("* t", "expected an operand, got '*'", 0),
        ("()", "empty parentheses", 0),
        ("sin(t,)", "expected an operand before ')'", 6),
        ("atan2(t)", "atan2(y, x) takes 2 arguments, got 1", 0),
        ("sin(t, t)", "sin(x) takes 1 argument, got 2", 0),
        ("step()", "step(x) takes 1 argument, got 0", 0),
        ("sin", "function 'sin' must be called, e.g. sin(x)", 0),
        ("pi(2)", "'pi' is not a function", 2),
        ("t(2)", "'t' is not a function", 1),
        ("1e", "malformed number '1e'", 0),
        ("1.2.3", "malformed number '1.2.'", 0),
        ("t // 2", "'//' is not allowed; use floor(a / b)", 2),
        ("t % 2", "'%' is not allowed", 2),
        ("t < 1", "comparisons are not allowed", 2),
        ("t if t else 1", "unexpected 'if' after a complete operand", 2),
        ("{t}", "braces are not allowed", 0),
        ("t ° 2", "unexpected character '°'", 2),
        ("t²", "unexpected character '²'", 1),
    ],
)
def test_rejections(text, message, column):
    with pytest.raises(ExpressionError) as info:
        parse_expression(text)
    error = info.value
    assert error.reason.startswith(message), error.reason
    assert error.column == column
    assert error.text == text
    assert isinstance(error, EmdynError)


def test_nesting_limit():
    ok = "(" * ex.MAX_NESTING + "t" + ")" * ex.MAX_NESTING
    assert evaluate(parse_expression(ok), 1.5) == 1.5
    deep = "(" * (ex.MAX_NESTING + 1) + "t" + ")" * (ex.MAX_NESTING + 1)
    with pytest.raises(ExpressionError, match="nested too deeply") as info:
        parse_expression(deep)
    assert info.value.column == ex.MAX_NESTING
    with pytest.raises(ExpressionError, match="nested too deeply"):
        parse_expression("-" * 100 + "t")
    with pytest.raises(ExpressionError, match="nested too deeply"):
        parse_expression("sin(" * 100 + "t" + ")" * 100)
    with pytest.raises(ExpressionError, match="nested too deeply"):
        parse_expression("2^" * 100 + "t")


def test_tree_depth_and_length_limits():
    parse_expression("+".join(["t"] * 150))  # a long but reasonable sum is fine
    with pytest.raises(ExpressionError, match="tree deeper than"):
        parse_expression("+".join(["t"] * 300))
    with pytest.raises(ExpressionError, match="longer than"):
        parse_expression("t" + "+t" * ex.MAX_TEXT_LENGTH)


def test_fuzz_only_expression_errors():
    # Random text over the grammar's characters (and some hostile ones) either
    # parses, and then prints back to the same tree, or raises ExpressionError.
    import random

    rng = random.Random(99)
    alphabet = list("t0123456789.eE+-*/^(),  '\"_[]=;") + ["sin", "pi", "atan2", "step", "**", "1e5", "os"]
    parsed = 0
    for _ in range(3000):
        text = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 12)))
        try:
            expr = parse_expression(text)
        except ExpressionError as error:
            assert 0 <= error.column <= len(text)
            continue
        parsed += 1
        assert parse_expression(format_expression(expr)) == expr
        evaluate(expr, np.array([0.5, 2.0]))
    assert parsed > 50


def test_non_string_rejected():
    with pytest.raises(ExpressionError, match="must be text"):
        parse_expression(3.0)


def test_error_message_format():
    with pytest.raises(ExpressionError) as info:
        parse_expression("cso(t)")
    assert str(info.value) == "unknown name 'cso'; did you mean 'cos'? at column 1 of 'cso(t)'"


def test_ast_validation():
    with pytest.raises(ValueError):
        Num(math.inf)
    with pytest.raises(ValueError):
        Call("sin", (T, T))
    with pytest.raises(ValueError):
        Call("eval", (T,))
    with pytest.raises(ValueError):
        Bin("%", T, T)


# ---------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text",
    [
        "15*cos(pi*t)",
        "2*t^2 - 1",
        "-t^2",
        "(-t)^2",
        "2^3^2",
        "(2^3)^2",
        "t - (1 - t)",
        "t / (2 * t)",
        "t / 2 * t",
        "--t",
        "2^-t^2",
        "-(t + 1) * 3",
        "atan2(-t, 1 - t) + min(t, 0.1) - 1.5e-30",
        "step(t - 1) - step(t - 2)",
    ],
)
def test_print_round_trip(text):
    expr = parse_expression(text)
    assert parse_expression(format_expression(expr)) == expr
    assert str(expr) == format_expression(expr)


def test_print_minimal_parentheses():
    assert format_expression(parse_expression("((t+1))*(2)")) == "(t + 1) * 2"
    assert format_expression(parse_expression("(-t)^(2)")) == "(-t)^2"
    assert format_expression(parse_expression("2*pi*t")) == "2 * pi * t"
    assert format_expression(Bin("*", T, Num(-2.5))) == "t * -2.5"
    assert format_expression(Bin("^", Num(-2.0), T)) == "(-2)^t"


# ---------------------------------------------------------------------------
# One-sided evaluation (numpy)
# ---------------------------------------------------------------------------


def test_side_limits_numpy():
    expr = parse_expression("step(t - 0.5) + 2*floor(t) + sign(t - 3)")
    assert evaluate(expr, 0.5, side=-1) == -1.0
    assert evaluate(expr, 0.5, side=+1) == 0.0
    assert evaluate(expr, 0.5, side=0) == 0.0
    assert evaluate(expr, 1.0, side=-1) == 0.0
    assert evaluate(expr, 1.0, side=+1) == 2.0
    assert evaluate(expr, 3.0, side=-1) == 4.0
    assert evaluate(expr, 3.0, side=0) == 7.0
    assert evaluate(expr, 3.0, side=+1) == 8.0
    # Away from jumps the side is irrelevant and smooth parts are exact at t.
    smooth = parse_expression("sin(t) * step(t - 10)")
    assert evaluate(smooth, 10.25, side=-1) == math.sin(10.25)


def test_side_limits_inexact_and_nonaffine():
    # 3*tb - 0.3 is not exactly 0 at the nearest double tb to 0.1,
    # and sin(pi*t) is not exactly 0 at t = 1: the shift handles both.
    expr = parse_expression("step(3*t - 0.3)")
    (tb,) = discontinuities(expr)
    assert (evaluate(expr, tb, -1), evaluate(expr, tb, +1)) == (0.0, 1.0)
    wave = parse_expression("step(sin(pi*t))")
    assert (evaluate(wave, 1.0, -1), evaluate(wave, 1.0, +1)) == (1.0, 0.0)


def test_side_validation():
    with pytest.raises(ValueError, match="side"):
        evaluate(T, 1.0, side=2)


def test_side_shift_size():
    assert ex.side_shift(0.5, +1) == 0.5 + 2.0**-32
    assert ex.side_shift(8.0, -1) == 8.0 - 8.0 * 2.0**-32


# ---------------------------------------------------------------------------
# Static analysis
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("step(t - 0.5)", (0.5,)),
        ("step(t-1) - step(t-2)", (1.0, 2.0)),
        ("3 * step(2*t - 1) + sign(4 - t)", (0.5, 4.0)),
        ("sin(t) * step((t - 1) / 4 + 1)", (-3.0,)),
        ("step(-(t - 2) * 2)", (2.0,)),
        ("step(2*pi*t - pi)", (0.5,)),
        ("exp(step(t - 1) * t)", (1.0,)),  # nested jumps propagate
        ("step(sin(t))", ()),  # non-affine argument: documented as not found
        ("step(t*t - 1)", ()),
        ("step(1 - 2)", ()),  # constant argument: no jump
        ("floor(t)", ()),  # floor/ceil need a window
        ("sin(t) + abs(t - 1)", ()),  # kinks are not jumps
        ("1 / (t - 1)", ()),  # poles are not reported
    ],
)
def test_discontinuities(text, expected):
    assert discontinuities(parse_expression(text)) == pytest.approx(expected, rel=1e-15)


def test_discontinuities_floor_ceil_window():
    assert discontinuities(parse_expression("floor(2*t)"), (0.0, 2.0)) == (0.0, 0.5, 1.0, 1.5, 2.0)
    assert discontinuities(parse_expression("ceil(t - 0.25)"), (0.0, 2.0)) == (0.25, 1.25)
    assert discontinuities(parse_expression("floor(-t) + step(t - 0.7)"), (0.0, 1.5)) == (0.0, 0.7, 1.0)
    with pytest.raises(ValueError, match="more than"):
        discontinuities(parse_expression("floor(1e9*t)"), (0.0, 1.0))
    with pytest.raises(ValueError, match="window"):
        discontinuities(parse_expression("floor(t)"), (1.0, 0.0))


def test_kinks():
    assert kinks(parse_expression("abs(t - 2) + max(0, t - 1) + min(t, 3 - t)")) == (1.0, 1.5, 2.0)
    assert kinks(parse_expression("abs(sin(t))")) == ()
    assert kinks(parse_expression("max(t, t + 1)")) == ()  # parallel lines never cross


def test_affine_coefficients():
    assert ex.affine_coefficients(parse_expression("2*(t - 1)/4 + pi")) == (0.5, -0.5 + math.pi)
    assert ex.affine_coefficients(parse_expression("t*t")) is None
    assert ex.affine_coefficients(parse_expression("t/t")) is None
    assert ex.affine_coefficients(parse_expression("t/0")) is None


# ---------------------------------------------------------------------------
# Bytecode
# ---------------------------------------------------------------------------


def _header_opcodes():
    text = HEADER.read_text()
    body = re.search(r"enum\s+emdyn_opcode\s*\{(.*?)\};", text, re.S).group(1)
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    return {name: int(number) for name, number in re.findall(r"EMDYN_OP_(\w+)\s*=\s*(\d+)", body)}


def test_opcodes_are_the_headers_and_every_one_is_used():
    """The opcodes come from signals.h (read by emdyn.runtime.headers; here by a regex of
    its own), no two share a number, and the expression language uses each of them."""
    header = _header_opcodes()
    assert header == OP
    assert len(set(header.values())) == len(header)
    used = {fn.upper() for fn in ex.FUNCTIONS} | {"ADD", "SUB", "MUL", "DIV", "POW", "CONST", "VAR", "NEG"}
    assert used == set(OP)


def test_side_constants_match_header():
    text = HEADER.read_text()
    rel = float(re.search(r"#define\s+EMDYN_SIDE_SHIFT_REL\s+(\S+)", text).group(1))
    floor = float(re.search(r"#define\s+EMDYN_SIDE_SHIFT_FLOOR\s+(\S+)", text).group(1))
    assert (rel, floor) == (ex.SIDE_SHIFT_REL, ex.SIDE_SHIFT_FLOOR)


def test_to_rpn_layout():
    ops, consts, depth = to_rpn(parse_expression("2*t^2 - 1"))
    C = OP["CONST"]
    assert ops == (C, 0, OP["VAR"], C, 0, OP["POW"], OP["MUL"], C, 1, OP["SUB"])
    assert consts == (2.0, 1.0)
    assert depth == 3
    ops, consts, depth = to_rpn(parse_expression("atan2(t, -t)"))
    assert ops == (OP["VAR"], OP["VAR"], OP["NEG"], OP["ATAN2"])
    assert (consts, depth) == ((), 2)
    assert to_rpn(parse_expression("pow(t, 2)"))[0] == to_rpn(parse_expression("t^2"))[0]


def _run_rpn(ops, consts, t):
    """Minimal Python interpreter of the bytecode (checks to_rpn, not C)."""
    kernels = {OP[name.upper()]: fn for name, fn in ex.FUNCTIONS.items()}
    binary = {OP[code]: ex._BINARY_KERNELS[op] for op, code in
              {"+": "ADD", "-": "SUB", "*": "MUL", "/": "DIV", "^": "POW"}.items()}
    stack, k, deepest = [], 0, 0
    while k < len(ops):
        op = ops[k]
        if op == OP["CONST"]:
            stack.append(consts[ops[k + 1]])
            k += 2
            deepest = max(deepest, len(stack))
            continue
        if op == OP["VAR"]:
            stack.append(t)
        elif op == OP["NEG"]:
            stack.append(-stack.pop())
        elif op in binary:
            b, a = stack.pop(), stack.pop()
            stack.append(binary[op](a, b))
        else:
            fn = kernels[op]
            args = [stack.pop() for _ in range(fn.arity)][::-1]
            stack.append(fn.kernel(*args))
        deepest = max(deepest, len(stack))
        k += 1
    assert len(stack) == 1
    return stack[0], deepest


@pytest.mark.parametrize(
    "text",
    ["15*cos(pi*t)", "2*t^2 - 1", "-t^2", "max(t, 1) * min(2, t) + pow(t, 0.5)", "t - (t - (t - (t - 1)))", "5"],
)
def test_rpn_matches_tree(text):
    expr = parse_expression(text)
    ops, consts, depth = to_rpn(expr)
    t = np.linspace(0.1, 3.0, 11)
    result, deepest = _run_rpn(ops, consts, t)
    np.testing.assert_array_equal(np.broadcast_to(result, t.shape), evaluate(expr, t))
    assert deepest == depth


def test_rpn_dedupes_constants_bitwise():
    _, consts, _ = to_rpn(Bin("+", Bin("+", Num(0.0), Num(-0.0)), Bin("+", Num(1.0), Num(1.0))))
    assert len(consts) == 3
    assert math.copysign(1.0, consts[1]) < 0


def test_source_has_no_dynamic_code_or_casadi():
    source = Path(ex.__file__).read_text()
    assert not re.search(r"\b(eval|exec|compile)\(|literal_eval|import casadi|from casadi", source)
