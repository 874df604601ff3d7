"""Property-based tests (hypothesis) of the two small languages a spec is written in: the
expression language of inputs and the unit parser of every dimensioned field.

Invariants, for any input hypothesis makes:

- parsing text gives an expression or an ExpressionError, nothing else, in bounded time;
- an expression printed and parsed back evaluates to the same doubles, and prints the same;
- the bytecode the C runtime runs computes exactly what numpy computes from the tree;
- unit text gives a finite SI float or a UnitError, nothing else; scaling the number scales
  the value; prefixes and compound units convert as their definitions say.

``EMDYN_PROPERTY_EXAMPLES`` sets the examples per property (default 200; the ``slow``
marker's runs use more).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emdyn.errors import ExpressionError
from emdyn.runtime.signal_code import to_rpn
from emdyn.spec import expressions as ex
from emdyn.spec import units as U

EXAMPLES = int(os.environ.get("EMDYN_PROPERTY_EXAMPLES", "200"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                    derandomize=True)

# -- expressions -----------------------------------------------------------------------
_NUMBERS = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
_UNARY = sorted(n for n, f in ex.FUNCTIONS.items() if f.arity == 1)
_BINARY_FUNCTIONS = sorted(n for n, f in ex.FUNCTIONS.items() if f.arity == 2)


def _extend(children):
    return st.one_of(
        st.builds(ex.Neg, children),
        st.builds(ex.Bin, st.sampled_from(ex.BINARY_OPERATORS), children, children),
        st.builds(lambda name, a: ex.Call(name, (a,)), st.sampled_from(_UNARY), children),
        st.builds(lambda name, a, b: ex.Call(name, (a, b)), st.sampled_from(_BINARY_FUNCTIONS), children, children),
    )


EXPRESSIONS = st.recursive(st.one_of(st.builds(ex.Num, _NUMBERS), st.just(ex.Var())), _extend, max_leaves=12)
TIMES = np.array([0.0, 0.25, 1.0, 1.5, 2.0, 3.7, 10.0])


def _same_doubles(a, b) -> bool:
    a, b = np.broadcast_to(a, TIMES.shape), np.broadcast_to(b, TIMES.shape)
    return bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


@SETTINGS
@given(st.text(max_size=80))
def test_any_text_parses_or_is_an_expression_error(text):
    try:
        expr = ex.parse_expression(text)
    except ExpressionError:
        return
    assert isinstance(expr, (ex.Num, ex.Var, ex.Neg, ex.Bin, ex.Call))


@SETTINGS
@given(st.lists(st.sampled_from(["t", "1", "2.5", "pi", "(", ")", "+", "-", "*", "/", "^", "**", ",", "sin",
                                 "max", "step", "e", " ", "1e3", "abs"]), max_size=40))
def test_token_soup_parses_or_is_an_expression_error(tokens):
    """Text near the grammar (its own tokens in any order) reaches the parser's deeper
    paths, where an unbalanced call or a dangling operator must still be ExpressionError."""
    test_any_text_parses_or_is_an_expression_error.hypothesis.inner_test("".join(tokens))


@SETTINGS
@given(EXPRESSIONS)
def test_printing_and_parsing_back_keeps_the_values(expr):
    text = ex.format_expression(expr)
    back = ex.parse_expression(text)
    with np.errstate(all="ignore"):
        assert _same_doubles(ex.evaluate(back, TIMES), ex.evaluate(expr, TIMES)), text
    assert ex.format_expression(back) == text


def _run_program(ops, consts, t):
    """A Python stack machine of signals.c's opcodes (the C's own agreement with numpy is
    tests/test_signals.py's; this checks what the compiler emits)."""
    from emdyn.runtime.signal_code import OPCODES

    names = {v: k for k, v in OPCODES.items()}
    binary = {"ADD": np.add, "SUB": np.subtract, "MUL": np.multiply, "DIV": np.divide, "POW": np.power}
    kernels = {n.upper(): f for n, f in ex.FUNCTIONS.items()}
    stack, k = [], 0
    while k < len(ops):
        name = names[ops[k]]
        if name == "CONST":
            stack.append(consts[ops[k + 1]])  # a scalar, as evaluate() has it (numpy's x**0.5 is sqrt)
            k += 2
            continue
        if name == "VAR":
            stack.append(t)
        elif name == "NEG":
            stack.append(-stack.pop())
        elif name in binary and name not in kernels:
            b, a = stack.pop(), stack.pop()
            stack.append(binary[name](a, b))
        else:
            fn = kernels[name]
            args = [stack.pop() for _ in range(fn.arity)][::-1]
            stack.append(fn.kernel(*args))
        k += 1
    assert len(stack) == 1
    return stack[0]


@SETTINGS
@given(EXPRESSIONS)
def test_the_bytecode_computes_what_the_tree_computes(expr):
    ops, consts, depth = to_rpn(expr)
    assert depth >= 1 and len({c.hex() for c in consts}) == len(consts)
    with np.errstate(all="ignore"):
        assert _same_doubles(_run_program(ops, consts, TIMES), ex.evaluate(expr, TIMES))


# -- units -----------------------------------------------------------------------------
_DIMENSIONS = [U.LENGTH, U.MASS, U.TIME, U.ANGLE, U.VOLTAGE, U.CURRENT, U.RESISTANCE, U.INDUCTANCE, U.TORQUE,
               U.BACK_EMF, U.TORQUE_CONSTANT, U.ROT_DAMPING, U.INERTIA, U.ANGULAR_VELOCITY, U.DIMENSIONLESS,
               U.FREQUENCY, U.LINEAR_GEAR]
_UNIT_WORDS = ["m", "mm", "kg", "g", "s", "ms", "rad", "deg", "rpm", "krpm", "V", "mV", "A", "mA", "ohm", "H",
               "mH", "N", "Hz", "W", "J", "percent", "min", "h", "*", "/", "^", "2", "-1", "(", ")", " ", "0",
               "_", ".", "µ", "Ω", "°", "e"]


@SETTINGS
@given(st.text(max_size=40), st.sampled_from(_DIMENSIONS))
def test_any_text_is_a_finite_si_value_or_a_unit_error(text, dim):
    try:
        value = U.to_si(text, dim)
    except U.UnitError:
        return
    assert isinstance(value, float) and math.isfinite(value), (text, value)


_UNIT_NAMES = st.sampled_from([w for w in _UNIT_WORDS if w.strip() and w not in "*/^()_."] + ["1", "10", "1e300"])
UNIT_TEXT = st.recursive(_UNIT_NAMES, lambda inner: st.one_of(
    st.builds(lambda a, op, b: f"{a}{op}{b}", inner, st.sampled_from(["*", "/", " / ", "*"]), inner),
    st.builds(lambda a, k: f"{a}^{k}", inner, st.sampled_from(["2", "-1", "0", "0.5", "400"])),
    st.builds(lambda a: f"({a})", inner)), max_leaves=5)
NUMBERS_TEXT = st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(repr),
                         st.sampled_from(["0", "1e308", "-1e308", "1e-320", "9" * 400]))


@SETTINGS
@given(NUMBERS_TEXT, UNIT_TEXT, st.sampled_from(_DIMENSIONS))
def test_a_number_with_any_unit_expression_is_a_finite_value_or_a_unit_error(number, unit, dim):
    """Compound units, powers, zeros in a quotient, numbers at the ends of the doubles."""
    test_any_text_is_a_finite_si_value_or_a_unit_error.hypothesis.inner_test(f"{number} {unit}", dim)


_CONVERSIONS = [("mm", U.LENGTH, 1e-3), ("km", U.LENGTH, 1e3), ("g", U.MASS, 1e-3), ("ms", U.TIME, 1e-3),
                ("mH", U.INDUCTANCE, 1e-3), ("mA", U.CURRENT, 1e-3), ("kV", U.VOLTAGE, 1e3),
                ("deg", U.ANGLE, math.pi / 180), ("rpm", U.ANGULAR_VELOCITY, 2 * math.pi / 60),
                ("N*mm", U.TORQUE, 1e-3), ("g*cm^2", U.INERTIA, 1e-7), ("V/krpm", U.BACK_EMF, 60 / (2e3 * math.pi)),
                ("N*m/A", U.TORQUE_CONSTANT, 1.0), ("kohm", U.RESISTANCE, 1e3), ("percent", U.DIMENSIONLESS, 1e-2)]


@SETTINGS
@given(st.floats(min_value=-1e9, max_value=1e9, allow_nan=False), st.sampled_from(_CONVERSIONS))
def test_units_convert_by_their_definition(number, conversion):
    unit, dim, factor = conversion
    assert U.to_si(f"{number!r} {unit}", dim) == pytest.approx(number * factor, rel=1e-12, abs=1e-300)
    assert U.to_si(number, dim) == number  # a plain number is SI already
