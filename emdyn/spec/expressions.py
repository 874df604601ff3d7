"""Safe arithmetic expressions in the single variable ``t`` (time, seconds).

Input signals of a spec, e.g. a motor's driver voltage ``V_in(t)`` [V], may be
written as formulas such as ``15*cos(pi*t)`` or ``step(t-1) - step(t-2)``.
This module turns such text into a small, immutable AST without ever handing
user text to Python (no ``eval``, ``exec``, ``compile`` or ``ast``): a
hand-written tokenizer feeds a recursive-descent parser that only knows the
whitelisted grammar below, so ``__import__('os')`` or ``os.system`` are parse
errors, not code.

Grammar (lowest to highest precedence)::

    expr    := term (('+' | '-') term)*
    term    := unary (('*' | '/') unary)*
    unary   := ('+' | '-') unary | power
    power   := atom (('^' | '**') unary)?      # right-associative
    atom    := NUMBER | 't' | 'pi' | 'e' | NAME '(' args ')' | '(' expr ')'

so ``-t^2`` is ``-(t^2)``, ``2^3^2`` is ``2^(3^2)`` and ``2^-1`` is ``0.5``,
as in mathematics.

The AST can be evaluated with numpy (:func:`evaluate`), inspected for jumps
(:func:`discontinuities`) and slope kinks (:func:`kinks`), printed back to
text (:func:`format_expression`); the stack bytecode ``emdyn/runtime/signals.c``
runs is compiled from it by :mod:`emdyn.runtime.signal_code`. The spec layer does
not depend on CasADi; the CasADi translation lives in :mod:`emdyn.electrical.signals`.

One-sided evaluation
--------------------
At a jump the integrator needs the left or the right limit. The piecewise-
constant functions ``step``, ``sign``, ``floor`` and ``ceil`` therefore take
their branch from their argument evaluated at the shifted time
``t + side*h`` with ``h = SIDE_SHIFT_REL * max(|t|, SIDE_SHIFT_FLOOR)``
(about 0.23 ns for ``|t| <= 1 s``), while everything smooth is evaluated at
``t`` itself. With ``side=+1`` a jump at ``tb`` is thus seen as already
passed for ``t >= tb - h``, with ``side=-1`` not yet passed for
``t <= tb + h``; ``side=0`` is the plain pointwise value. The shift is far
above the rounding error of the argument (about ``2**20`` times) and works
whether or not the jump time is exactly representable or the argument
affine. Jumps closer together than ``h`` cannot be told apart. The C runtime
implements the identical rule with the identical constants.
"""

from __future__ import annotations

import difflib
import keyword
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emdyn.errors import ExpressionError

__all__ = [
    "Num",
    "Var",
    "Neg",
    "Bin",
    "Call",
    "Expr",
    "FUNCTIONS",
    "CONSTANTS",
    "VARIABLE",
    "MAX_NESTING",
    "MAX_TREE_DEPTH",
    "MAX_TEXT_LENGTH",
    "SIDE_SHIFT_REL",
    "SIDE_SHIFT_FLOOR",
    "parse_expression",
    "evaluate",
    "format_expression",
    "discontinuities",
    "kinks",
    "affine_coefficients",
    "side_shift",
]

# ---------------------------------------------------------------------------
# Limits and constants
# ---------------------------------------------------------------------------

#: Deepest allowed nesting of parentheses, calls, unary signs and exponents.
#: Bounds the parser's recursion so hostile input cannot exhaust the stack.
MAX_NESTING = 64
#: Deepest allowed AST (this also counts long chains like ``t+t+...+t``),
#: so the recursive tree walks below stay far from Python's recursion limit.
MAX_TREE_DEPTH = 200
#: Longest accepted expression text [characters].
MAX_TEXT_LENGTH = 10_000

#: Relative size of the one-sided time shift (2**-32, exact in binary).
SIDE_SHIFT_REL = 2.0**-32
#: Time [s] below which the one-sided shift stops shrinking.
SIDE_SHIFT_FLOOR = 1.0

#: The only free variable.
VARIABLE = "t"
#: Named constants; they become :class:`Num` nodes when parsed.
CONSTANTS = {"pi": math.pi, "e": math.e}

#: The binary operators, in the order of precedence levels of the grammar.
BINARY_OPERATORS = ("+", "-", "*", "/", "^")


def _step(x):
    """Heaviside step: 0 for x < 0, 1 for x >= 0, NaN stays NaN."""
    return np.where(x >= 0.0, 1.0, np.where(x < 0.0, 0.0, x))


@dataclass(frozen=True)
class _Function:
    """One whitelisted function: its arity, numpy kernel and signature text. (Its C
    opcode is EMDYN_OP_<NAME> of signals.h: :mod:`emdyn.runtime.signal_code`.)"""

    arity: int
    kernel: Callable
    signature: str
    piecewise_constant: bool = False


#: Whitelisted functions. ``log`` is the natural logarithm; ``min``/``max``
#: ignore a NaN argument like C's fmin/fmax.
FUNCTIONS: dict[str, _Function] = {
    "sin": _Function(1, np.sin, "sin(x)"),
    "cos": _Function(1, np.cos, "cos(x)"),
    "tan": _Function(1, np.tan, "tan(x)"),
    "asin": _Function(1, np.arcsin, "asin(x)"),
    "acos": _Function(1, np.arccos, "acos(x)"),
    "atan": _Function(1, np.arctan, "atan(x)"),
    "atan2": _Function(2, np.arctan2, "atan2(y, x)"),
    "sinh": _Function(1, np.sinh, "sinh(x)"),
    "cosh": _Function(1, np.cosh, "cosh(x)"),
    "tanh": _Function(1, np.tanh, "tanh(x)"),
    "exp": _Function(1, np.exp, "exp(x)"),
    "log": _Function(1, np.log, "log(x)"),
    "log10": _Function(1, np.log10, "log10(x)"),
    "sqrt": _Function(1, np.sqrt, "sqrt(x)"),
    "abs": _Function(1, np.abs, "abs(x)"),
    "sign": _Function(1, np.sign, "sign(x)", piecewise_constant=True),
    "floor": _Function(1, np.floor, "floor(x)", piecewise_constant=True),
    "ceil": _Function(1, np.ceil, "ceil(x)", piecewise_constant=True),
    "min": _Function(2, np.fmin, "min(a, b)"),
    "max": _Function(2, np.fmax, "max(a, b)"),
    "pow": _Function(2, np.power, "pow(a, b)"),
    "step": _Function(1, _step, "step(x)", piecewise_constant=True),
}

# ---------------------------------------------------------------------------
# AST
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Num:
    """A finite numeric constant."""

    value: float

    def __post_init__(self):
        value = float(self.value)
        if not math.isfinite(value):
            raise ValueError(f"Num needs a finite value, got {self.value!r}")
        object.__setattr__(self, "value", value)

    def __str__(self) -> str:
        return format_expression(self)


@dataclass(frozen=True)
class Var:
    """The time variable ``t`` [s]."""

    def __str__(self) -> str:
        return VARIABLE


@dataclass(frozen=True)
class Neg:
    """Unary minus."""

    arg: Expr

    def __str__(self) -> str:
        return format_expression(self)


@dataclass(frozen=True)
class Bin:
    """Binary operation; ``op`` is one of ``+ - * / ^`` (``**`` parses as ``^``)."""

    op: str
    left: Expr
    right: Expr

    def __post_init__(self):
        if self.op not in BINARY_OPERATORS:
            raise ValueError(f"unknown binary operator {self.op!r}")

    def __str__(self) -> str:
        return format_expression(self)


@dataclass(frozen=True)
class Call:
    """Call of a whitelisted function with exactly its arity of arguments."""

    name: str
    args: tuple

    def __post_init__(self):
        object.__setattr__(self, "args", tuple(self.args))
        fn = FUNCTIONS.get(self.name)
        if fn is None:
            raise ValueError(f"unknown function {self.name!r}")
        if len(self.args) != fn.arity:
            raise ValueError(f"{fn.signature} takes {fn.arity} argument(s), got {len(self.args)}")

    def __str__(self) -> str:
        return format_expression(self)


Expr = Num | Var | Neg | Bin | Call

# ---------------------------------------------------------------------------
# Tokenizer
# ---------------------------------------------------------------------------

_NUMBER, _NAME, _OP, _END, _BAD = "number", "name", "op", "end", "bad"
# Single characters the grammar uses ('.' and '[' are tokens only so that the
# parser can name the construct, e.g. attribute access, in its message).
_OP_CHARS = set("+-*/^(),.[]")
_QUOTES = set("'\"`")
# Characters that mean the user wrote something else than an expression.
_FORBIDDEN = {
    "=": "'=' is not allowed: an expression cannot assign or compare",
    ";": "';' is not allowed: write a single expression",
    ":": "':' is not allowed: write a single arithmetic expression",
    "%": "'%' is not allowed; there is no modulo operator",
    "<": "comparisons are not allowed; use step(x) for a switch",
    ">": "comparisons are not allowed; use step(x) for a switch",
    "!": "'!' is not allowed; there are no logical operators",
    "&": "'&' is not allowed; there are no logical operators",
    "|": "'|' is not allowed; use abs(x) for an absolute value",
    "{": "braces are not allowed; use parentheses",
    "}": "braces are not allowed; use parentheses",
    "@": "'@' is not allowed",
    "#": "comments are not allowed",
    "\\": "backslashes are not allowed",
    "$": "'$' is not allowed",
    "?": "'?' is not allowed",
    "~": "'~' is not allowed",
}


@dataclass(frozen=True)
class _Token:
    kind: str
    text: str
    column: int
    value: float = 0.0


def _is_digit(c: str) -> bool:
    # str.isdigit() also accepts e.g. '²' and Arabic-Indic digits; only ASCII counts.
    return "0" <= c <= "9"


def _scan_number(text: str, i: int) -> tuple[_Token, int]:
    """Scan ``digits [. digits] [e [+-] digits]`` (or ``.digits ...``) at ``i``."""
    start = i
    n = len(text)
    while i < n and _is_digit(text[i]):
        i += 1
    if i < n and text[i] == ".":
        i += 1
        while i < n and _is_digit(text[i]):
            i += 1
    if text[start:i] == ".":
        raise ExpressionError("'.' is not allowed here", text, start)
    if i < n and text[i] in "eE":
        j = i + 1
        if j < n and text[j] in "+-":
            j += 1
        if j < n and _is_digit(text[j]):
            while j < n and _is_digit(text[j]):
                j += 1
            i = j
        else:
            raise ExpressionError(
                f"malformed number '{text[start:j]}': an exponent needs digits, e.g. 1.5e-3"
                " (for Euler's number write 2*e)",
                text,
                start,
            )
    if i < n and (text[i] == "." or _is_digit(text[i])):
        raise ExpressionError(f"malformed number '{text[start:i + 1]}'", text, start)
    literal = text[start:i]
    # float() only ever sees a string matching the number pattern above.
    value = float(literal)
    if not math.isfinite(value):
        raise ExpressionError(f"number '{literal}' overflows to infinity", text, start)
    return _Token(_NUMBER, literal, start, value), i


def _tokenize(text: str) -> list[_Token]:
    """Split ``text`` into tokens.

    A character outside the grammar ends the list with a ``_BAD`` token that
    carries the message; the parser raises it only when it gets there, so
    errors are reported in reading order (``__import__('os')`` is an unknown
    name at column 0 rather than a string at column 11).
    """
    tokens: list[_Token] = []
    try:
        _scan(text, tokens)
    except ExpressionError as error:
        tokens.append(_Token(_BAD, error.reason, error.column))
        return tokens
    tokens.append(_Token(_END, "", len(text)))
    return tokens


def _scan(text: str, tokens: list) -> None:
    """Append the tokens of ``text``; raise at the first character outside the grammar."""
    i = 0
    n = len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
        elif _is_digit(c) or (c == "." and i + 1 < n and _is_digit(text[i + 1])):
            token, i = _scan_number(text, i)
            tokens.append(token)
        elif c.isascii() and (c.isalpha() or c == "_"):
            j = i + 1
            while j < n and text[j].isascii() and (text[j].isalnum() or text[j] == "_"):
                j += 1
            tokens.append(_Token(_NAME, text[i:j], i))
            i = j
        elif c == "*" and text.startswith("**", i):
            tokens.append(_Token(_OP, "^", i))  # '**' is a synonym of '^'
            i += 2
        elif c == "/" and text.startswith("//", i):
            raise ExpressionError("'//' is not allowed; use floor(a / b)", text, i)
        elif c in _OP_CHARS:
            tokens.append(_Token(_OP, c, i))
            i += 1
        elif c in _QUOTES:
            raise ExpressionError("string literals are not allowed", text, i)
        elif c in _FORBIDDEN:
            raise ExpressionError(_FORBIDDEN[c], text, i)
        else:
            raise ExpressionError(f"unexpected character {c!r}", text, i)


# ---------------------------------------------------------------------------
# Parser
# ---------------------------------------------------------------------------


def _suggest(name: str, candidates) -> str:
    """A '; did you mean ...' hint, or the list of valid names."""
    close = difflib.get_close_matches(name, sorted(candidates), n=1, cutoff=0.6)
    if close:
        return f"; did you mean '{close[0]}'?"
    return "; valid names are " + ", ".join(sorted(candidates))


class _Parser:
    """Recursive descent over the token list; each method returns (node, depth)."""

    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.pos = 0

    # -- helpers -----------------------------------------------------------
    def peek(self) -> _Token:
        token = self.tokens[self.pos]
        if token.kind == _BAD:
            self.error(token.text, token.column)
        return token

    def advance(self) -> _Token:
        token = self.peek()
        self.pos += 1
        return token

    def error(self, message: str, column: int):
        raise ExpressionError(message, self.text, column)

    def at(self, op: str) -> bool:
        token = self.peek()
        return token.kind == _OP and token.text == op

    def check_nesting(self, nesting: int, column: int):
        if nesting > MAX_NESTING:
            self.error(f"expression nested too deeply (more than {MAX_NESTING} levels)", column)

    def check_depth(self, depth: int, column: int):
        if depth > MAX_TREE_DEPTH:
            self.error(
                f"expression too large (tree deeper than {MAX_TREE_DEPTH} levels); split long sums",
                column,
            )

    def describe(self, token: _Token) -> str:
        return "end of expression" if token.kind == _END else f"'{token.text}'"

    # -- grammar -----------------------------------------------------------
    def parse(self) -> Expr:
        if self.peek().kind == _END:
            self.error("empty expression", 0)
        node, _ = self.expr(0)
        token = self.peek()
        if token.kind != _END:
            self.unexpected_after_operand(token)
        return node

    def unexpected_after_operand(self, token: _Token):
        """Raise for a token that cannot follow a complete operand."""
        if token.kind == _OP and token.text == ",":
            self.error("',' is only allowed between function arguments", token.column)
        if token.kind == _OP and token.text == ")":
            self.error("unmatched ')'", token.column)
        if token.kind == _OP and token.text == ".":
            self.error("attribute access ('.') is not allowed", token.column)
        if token.kind == _OP and token.text == "[":
            self.error("subscripts ('[...]') are not allowed", token.column)
        if token.kind == _OP and token.text == "(":
            self.error("unexpected '('; only function names can be called (missing '*'?)", token.column)
        self.error(f"unexpected {self.describe(token)} after a complete operand (missing operator?)", token.column)

    def expr(self, nesting: int):
        left, depth = self.term(nesting)
        while self.at("+") or self.at("-"):
            op = self.advance()
            right, rdepth = self.term(nesting)
            depth = 1 + max(depth, rdepth)
            self.check_depth(depth, op.column)
            left = Bin(op.text, left, right)
        return left, depth

    def term(self, nesting: int):
        left, depth = self.unary(nesting)
        while self.at("*") or self.at("/"):
            op = self.advance()
            right, rdepth = self.unary(nesting)
            depth = 1 + max(depth, rdepth)
            self.check_depth(depth, op.column)
            left = Bin(op.text, left, right)
        return left, depth

    def unary(self, nesting: int):
        if self.at("-") or self.at("+"):
            op = self.advance()
            self.check_nesting(nesting + 1, op.column)
            arg, depth = self.unary(nesting + 1)
            if op.text == "+":
                return arg, depth
            self.check_depth(depth + 1, op.column)
            return Neg(arg), depth + 1
        return self.power(nesting)

    def power(self, nesting: int):
        base, depth = self.atom(nesting)
        if self.at("^"):
            op = self.advance()
            self.check_nesting(nesting + 1, op.column)
            # The exponent is a 'unary', which makes ^ right-associative and
            # allows 2^-1, while -t^2 stays -(t^2) because unary is above us.
            exponent, edepth = self.unary(nesting + 1)
            depth = 1 + max(depth, edepth)
            self.check_depth(depth, op.column)
            return Bin("^", base, exponent), depth
        return base, depth

    def atom(self, nesting: int):
        token = self.advance()
        if token.kind == _NUMBER:
            self.reject_postfix()
            return Num(token.value), 1
        if token.kind == _NAME:
            return self.name(token, nesting)
        if token.kind == _OP and token.text == "(":
            self.check_nesting(nesting + 1, token.column)
            if self.at(")"):
                self.error("empty parentheses", token.column)
            node, depth = self.expr(nesting + 1)
            self.expect_close(token)
            self.reject_postfix()
            return node, depth
        if token.kind == _END:
            self.error("expression ends where an operand was expected", token.column)
        if token.text == ",":
            self.error("',' is only allowed between function arguments", token.column)
        if token.text == ")":
            self.error("expected an operand before ')'", token.column)
        if token.text == "[":
            self.error("subscripts and lists ('[...]') are not allowed", token.column)
        if token.text == ".":
            self.error("'.' is not allowed here", token.column)
        self.error(f"expected an operand, got {self.describe(token)}", token.column)

    def reject_postfix(self):
        """Name the construct if an operand is followed by '.', '[' or '('."""
        token = self.peek()
        if token.kind == _OP and token.text in ".[(":
            self.unexpected_after_operand(token)

    def expect_close(self, opening: _Token):
        token = self.peek()
        if self.at(")"):
            self.advance()
            return
        if token.kind == _OP and token.text == ",":
            self.error("',' is only allowed between function arguments", token.column)
        if token.kind == _END:
            # pointed at the '(' left open: "missing ')' to close this '(' at column 4 of 'sin(t'"
            self.error("missing ')' to close this '('", opening.column)
        self.unexpected_after_operand(token)

    def name(self, token: _Token, nesting: int):
        name = token.text
        following = self.peek()
        # Attribute access and subscripts are named first: 'os.system' is
        # better reported as what it is than as an unknown name 'os'.
        if following.kind == _OP and following.text == ".":
            self.error("attribute access ('.') is not allowed", following.column)
        if following.kind == _OP and following.text == "[":
            self.error("subscripts ('[...]') are not allowed", following.column)
        if keyword.iskeyword(name):
            self.error(f"'{name}' is not allowed: only arithmetic in t", token.column)
        is_call = following.kind == _OP and following.text == "("
        if not is_call:
            if name == VARIABLE:
                return Var(), 1
            if name in CONSTANTS:
                return Num(CONSTANTS[name]), 1
            if name in FUNCTIONS:
                self.error(f"function '{name}' must be called, e.g. {FUNCTIONS[name].signature}", token.column)
            self.error(
                f"unknown name '{name}'" + _suggest(name, [VARIABLE, *CONSTANTS, *FUNCTIONS]),
                token.column,
            )
        fn = FUNCTIONS.get(name)
        if fn is None:
            if name == VARIABLE or name in CONSTANTS:
                self.error(f"'{name}' is not a function (missing '*'?)", following.column)
            self.error(f"unknown name '{name}'" + _suggest(name, FUNCTIONS), token.column)
        opening = self.advance()
        self.check_nesting(nesting + 1, opening.column)
        args = []
        depth = 0
        if not self.at(")"):
            while True:
                arg, adepth = self.expr(nesting + 1)
                args.append(arg)
                depth = max(depth, adepth)
                if self.at(","):
                    self.advance()
                    continue
                break
        self.expect_close(opening)
        if len(args) != fn.arity:
            plural = "argument" if fn.arity == 1 else "arguments"
            self.error(f"{fn.signature} takes {fn.arity} {plural}, got {len(args)}", token.column)
        self.check_depth(depth + 1, token.column)
        self.reject_postfix()
        return Call(name, tuple(args)), depth + 1


def parse_expression(text: str) -> Expr:
    """Parse an arithmetic expression in ``t``.

    Parameters
    ----------
    text : str
        The expression, e.g. ``"15*cos(pi*t)"``. ``t`` is time [s].

    Returns
    -------
    Expr
        The AST (``Num``, ``Var``, ``Neg``, ``Bin``, ``Call``).

    Raises
    ------
    ExpressionError
        For anything outside the grammar, with a 0-based ``column``.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expression must be text, got {type(text).__name__}", str(text), 0)
    if len(text) > MAX_TEXT_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_TEXT_LENGTH} characters", text[:40] + "...", 0)
    return _Parser(text).parse()


# ---------------------------------------------------------------------------
# Printing
# ---------------------------------------------------------------------------

# Binding strength used by the printer; higher binds tighter.
_PREC_SUM, _PREC_PRODUCT, _PREC_UNARY, _PREC_POWER, _PREC_ATOM = 1, 2, 3, 4, 5
_LARGEST_EXACT_INT = 2.0**53


def _format_number(value: float) -> str:
    """Shortest text that parses back to exactly ``value`` (``repr`` round-trips)."""
    magnitude = abs(value)
    for name, constant in CONSTANTS.items():
        if value == constant:
            return name
    if value == int(value) and magnitude < _LARGEST_EXACT_INT:
        return str(int(value)) if not (value == 0 and math.copysign(1, value) < 0) else "-0"
    return repr(value)


def _precedence(node: Expr) -> int:
    if isinstance(node, Num):
        return _PREC_UNARY if math.copysign(1.0, node.value) < 0 else _PREC_ATOM
    if isinstance(node, Neg):
        return _PREC_UNARY
    if isinstance(node, Bin):
        return {"+": _PREC_SUM, "-": _PREC_SUM, "*": _PREC_PRODUCT, "/": _PREC_PRODUCT, "^": _PREC_POWER}[node.op]
    return _PREC_ATOM


def format_expression(expr: Expr) -> str:
    """Print an AST as text that :func:`parse_expression` reads back.

    Only the parentheses the grammar needs are written; a negative ``Num``
    is printed like a unary minus (and so parses back as ``Neg(Num)``, with
    the same value).
    """

    def wrap(node: Expr, needed: bool) -> str:
        text = fmt(node)
        return f"({text})" if needed else text

    def fmt(node: Expr) -> str:
        if isinstance(node, Num):
            return _format_number(node.value)
        if isinstance(node, Var):
            return VARIABLE
        if isinstance(node, Neg):
            return "-" + wrap(node.arg, _precedence(node.arg) < _PREC_UNARY)
        if isinstance(node, Call):
            return f"{node.name}(" + ", ".join(fmt(a) for a in node.args) + ")"
        prec = _precedence(node)
        if node.op == "^":
            # The base must be an atom; the exponent may be a unary or power.
            left = wrap(node.left, _precedence(node.left) <= _PREC_POWER)
            right = wrap(node.right, _precedence(node.right) < _PREC_UNARY)
            return f"{left}^{right}"
        # Left-associative: equal precedence needs parentheses only on the right.
        left = wrap(node.left, _precedence(node.left) < prec)
        right = wrap(node.right, _precedence(node.right) <= prec)
        return f"{left} {node.op} {right}"

    return fmt(expr)


# ---------------------------------------------------------------------------
# numpy evaluation
# ---------------------------------------------------------------------------


def side_shift(t, side: int):
    """Time ``t + side*h`` at which piecewise-constant functions take their branch.

    Parameters
    ----------
    t : float or array_like
        Time [s].
    side : {-1, 0, +1}
        Which one-sided limit is wanted; 0 returns ``t`` unchanged.

    Returns
    -------
    numpy.ndarray
        The shifted time [s], ``h = SIDE_SHIFT_REL * max(|t|, SIDE_SHIFT_FLOOR)``.
    """
    side = _check_side(side)
    t = np.asarray(t, dtype=float)
    if side == 0:
        return t
    return t + side * (SIDE_SHIFT_REL * np.maximum(np.abs(t), SIDE_SHIFT_FLOOR))


def _check_side(side) -> int:
    if side not in (-1, 0, 1):
        raise ValueError(f"side must be -1, 0 or +1, got {side!r}")
    return int(side)


def evaluate(expr: Expr, t, side: int = 0):
    """Evaluate an AST with numpy.

    Parameters
    ----------
    expr : Expr
        Parsed expression.
    t : float or array_like
        Time(s) [s]; any shape, evaluation is elementwise.
    side : {-1, 0, +1}, optional
        0 (default) for the pointwise value, +1/-1 for the right/left limit
        at a jump (see the module docstring for the exact rule).

    Returns
    -------
    float or numpy.ndarray
        Value(s) in the unit of the expression; a float for scalar ``t``.
        Domain errors give NaN or inf silently, like the C runtime.
    """
    side = _check_side(side)
    tt = np.asarray(t, dtype=float)
    shifted = side_shift(tt, side) if side != 0 else None
    with np.errstate(all="ignore"):
        value, _ = _eval_pair(expr, tt, shifted)
        value = np.broadcast_to(np.asarray(value, dtype=float), tt.shape)
    if value.ndim == 0:
        return float(value)
    return np.array(value)


def _eval_pair(node: Expr, t, ts):
    """Value at ``t`` and, when ``ts`` is given, at the shifted time ``ts``.

    Piecewise-constant functions use the shifted argument for both, which is
    what makes the result a one-sided limit (module docstring).
    """
    if isinstance(node, Num):
        return node.value, (node.value if ts is not None else None)
    if isinstance(node, Var):
        return t, ts
    if isinstance(node, Neg):
        v, vs = _eval_pair(node.arg, t, ts)
        return np.negative(v), (np.negative(vs) if ts is not None else None)
    if isinstance(node, Bin):
        a, as_ = _eval_pair(node.left, t, ts)
        b, bs = _eval_pair(node.right, t, ts)
        kernel = _BINARY_KERNELS[node.op]
        return kernel(a, b), (kernel(as_, bs) if ts is not None else None)
    fn = FUNCTIONS[node.name]
    pairs = [_eval_pair(a, t, ts) for a in node.args]
    if ts is None:
        return fn.kernel(*(p[0] for p in pairs)), None
    shifted = fn.kernel(*(p[1] for p in pairs))
    if fn.piecewise_constant:
        return shifted, shifted
    return fn.kernel(*(p[0] for p in pairs)), shifted


_BINARY_KERNELS = {
    "+": np.add,
    "-": np.subtract,
    "*": np.multiply,
    "/": np.true_divide,
    "^": np.power,
}

# ---------------------------------------------------------------------------
# Static analysis
# ---------------------------------------------------------------------------


def _is_constant(node: Expr) -> bool:
    if isinstance(node, Num):
        return True
    if isinstance(node, Var):
        return False
    if isinstance(node, Neg):
        return _is_constant(node.arg)
    if isinstance(node, Bin):
        return _is_constant(node.left) and _is_constant(node.right)
    return all(_is_constant(a) for a in node.args)


def affine_coefficients(expr: Expr):
    """``(a, b)`` with ``expr == a*t + b`` when that is statically evident, else None.

    Recognised: constants (any sub-expression without ``t``), ``t``, sums,
    differences, negation, products with a constant factor and division by a
    constant. Anything else (e.g. ``t*t``, ``sin(t)``) is not affine here.

    Returns
    -------
    tuple of float or None
        Slope ``a`` [unit/s] and offset ``b`` [unit], or None.
    """
    if _is_constant(expr):
        with np.errstate(all="ignore"):
            value = float(evaluate(expr, 0.0))
        return (0.0, value) if math.isfinite(value) else None
    if isinstance(expr, Var):
        return (1.0, 0.0)
    if isinstance(expr, Neg):
        inner = affine_coefficients(expr.arg)
        return None if inner is None else (-inner[0], -inner[1])
    if not isinstance(expr, Bin):
        return None
    left = affine_coefficients(expr.left)
    right = affine_coefficients(expr.right)
    if left is None or right is None:
        return None
    (a1, b1), (a2, b2) = left, right
    if expr.op == "+":
        result = (a1 + a2, b1 + b2)
    elif expr.op == "-":
        result = (a1 - a2, b1 - b2)
    elif expr.op == "*" and a1 == 0.0:
        result = (b1 * a2, b1 * b2)
    elif expr.op == "*" and a2 == 0.0:
        result = (a1 * b2, b1 * b2)
    elif expr.op == "/" and a2 == 0.0 and b2 != 0.0:
        result = (a1 / b2, b1 / b2)
    else:
        return None
    return result if all(math.isfinite(c) for c in result) else None


def _root(coefficients):
    """Time where ``a*t + b == 0``, or None for a constant / non-affine argument."""
    if coefficients is None or coefficients[0] == 0.0:
        return None
    a, b = coefficients
    root = -b / a
    return root if math.isfinite(root) else None


def _integer_crossings(coefficients, window):
    """Times in ``window`` where ``a*t + b`` is an integer (jumps of floor/ceil)."""
    if coefficients is None or coefficients[0] == 0.0 or window is None:
        return []
    a, b = coefficients
    t0, t1 = window
    lo, hi = sorted((a * t0 + b, a * t1 + b))
    k_first, k_last = math.ceil(lo), math.floor(hi)
    if k_last - k_first + 1 > _MAX_INTEGER_CROSSINGS:
        raise ValueError(
            f"floor/ceil jumps {k_last - k_first + 1} times in window {window}; "
            f"more than {_MAX_INTEGER_CROSSINGS} is not supported"
        )
    times = [(k - b) / a for k in range(k_first, k_last + 1)]
    return [tk for tk in times if t0 <= tk <= t1]


#: Most floor/ceil jumps listed for one window (guards against huge lists).
_MAX_INTEGER_CROSSINGS = 100_000


def _walk(expr: Expr):
    """All nodes of ``expr`` (pre-order)."""
    stack = [expr]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, Neg):
            stack.append(node.arg)
        elif isinstance(node, Bin):
            stack.extend((node.right, node.left))
        elif isinstance(node, Call):
            stack.extend(reversed(node.args))


def _check_window(window):
    if window is None:
        return None
    t0, t1 = (float(w) for w in window)
    if not (math.isfinite(t0) and math.isfinite(t1) and t0 <= t1):
        raise ValueError(f"window must be finite (t_start, t_end) with t_start <= t_end, got {window!r}")
    return (t0, t1)


def discontinuities(expr: Expr, window=None) -> tuple:
    """Times where the expression jumps, as far as they can be found statically.

    Found: the zero of an affine argument of ``step`` and ``sign`` (e.g.
    ``step(t - 0.5)`` -> 0.5) anywhere in the expression, and, when a
    ``window`` is given, the times in it where an affine argument of
    ``floor`` or ``ceil`` crosses an integer (without a window these
    infinitely many jumps are not listed). Non-affine arguments
    (e.g. ``step(sin(t))``), poles such as ``1/(t-1)`` and jumps of
    constant arguments yield nothing. A listed time may be a removable
    jump (e.g. in ``step(t-1) - step(t-1)``); restarting there is harmless.

    Parameters
    ----------
    expr : Expr
    window : (float, float), optional
        ``(t_start, t_end)`` [s] for floor/ceil jumps.

    Returns
    -------
    tuple of float
        Sorted, unique jump times [s].
    """
    window = _check_window(window)
    times = set()
    for node in _walk(expr):
        if not isinstance(node, Call) or not FUNCTIONS[node.name].piecewise_constant:
            continue
        coefficients = affine_coefficients(node.args[0])
        if node.name in ("step", "sign"):
            root = _root(coefficients)
            if root is not None:
                times.add(root)
        else:
            times.update(_integer_crossings(coefficients, window))
    return tuple(sorted(times))


def kinks(expr: Expr) -> tuple:
    """Times where the expression's slope jumps, as far as found statically.

    Found: the zero of an affine argument of ``abs`` and the crossing of two
    affine arguments of ``min``/``max`` with different slopes. Non-affine
    arguments yield nothing.

    Returns
    -------
    tuple of float
        Sorted, unique times [s].
    """
    times = set()
    for node in _walk(expr):
        if not isinstance(node, Call):
            continue
        if node.name == "abs":
            root = _root(affine_coefficients(node.args[0]))
        elif node.name in ("min", "max"):
            first = affine_coefficients(node.args[0])
            second = affine_coefficients(node.args[1])
            if first is None or second is None:
                continue
            root = _root((first[0] - second[0], first[1] - second[1]))
        else:
            continue
        if root is not None:
            times.add(root)
    return tuple(sorted(times))
