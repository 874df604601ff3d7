"""Signals as the C runtime reads them: the fields of ``emdyn_signal`` (signals.h).

A table becomes its points; an expression of ``t`` becomes a postfix program of the
opcodes of ``enum emdyn_opcode``, whose numbers are read from signals.h (one source of
truth: a new or renumbered opcode there is a new or renumbered one here). The program
performs exactly the floating-point operations of :func:`emdyn.spec.expressions.evaluate`,
in the same order, so C and numpy agree to the last bit except where their elementary
functions differ (signals.c lists where).
"""

from __future__ import annotations

from emdyn.electrical import signals as sig
from emdyn.runtime.headers import runtime_declarations
from emdyn.spec import expressions as ex

_H = runtime_declarations()
#: ``emdyn_signal.kind`` and ``.interpolation`` codes (signals.h).
SIGNAL_TABLE = _H.constants["EMDYN_SIGNAL_TABLE"]
SIGNAL_PROGRAM = _H.constants["EMDYN_SIGNAL_PROGRAM"]
INTERPOLATIONS = {name: _H.constants[f"EMDYN_INTERP_{name.upper()}"] for name in sig.INTERPOLATION_NAMES}
#: Doubles of C stack per program slot (the value at t and at the side-shifted time).
STACK_DOUBLES_PER_SLOT = _H.constants["EMDYN_STACK_DOUBLES_PER_SLOT"]
#: Opcode name (signals.h without ``EMDYN_OP_``) -> number.
OPCODES = {name[len("EMDYN_OP_"):]: value for name, value in _H.enum("emdyn_opcode").members}
_BINARY = {"+": "ADD", "-": "SUB", "*": "MUL", "/": "DIV", "^": "POW"}
_MISSING = sorted(({n.upper() for n in ex.FUNCTIONS} | set(_BINARY.values()) | {"CONST", "VAR", "NEG"})
                  - set(OPCODES))
if _MISSING:  # the expression language grew a function the C runtime cannot run
    raise ImportError(f"signals.h has no opcode for {_MISSING}")
#: The encoding of a signal that uses none of the fields (every emitter fills all of them).
_EMPTY = {"kind": SIGNAL_TABLE, "interpolation": INTERPOLATIONS["hold"], "n_points": 0, "times": [], "values": [],
          "n_ops": 0, "ops": [], "consts": [], "max_stack": 0}
if set(_EMPTY) != set(_H.struct("emdyn_signal").names):  # a member of emdyn_signal this module does not fill
    raise ImportError(f"emdyn_signal has the members {_H.struct('emdyn_signal').names}; encode() fills "
                      f"{sorted(_EMPTY)}")


def to_rpn(expr: ex.Expr):
    """Compile to the postfix bytecode of ``emdyn/runtime/signals.c``.

    Each opcode is one int; ``CONST`` is followed by one more int, the index into
    ``consts``. Operands are evaluated left to right.

    Returns
    -------
    ops : tuple of int
    consts : tuple of float
        Deduplicated constants (bit-exact, so 0.0 and -0.0 stay distinct).
    max_stack_depth : int
        Most stack slots the program needs (the C keeps STACK_DOUBLES_PER_SLOT doubles
        per slot).
    """
    ops: list[int] = []
    consts: list[float] = []
    index: dict[str, int] = {}
    depth = max_depth = 0

    def push():
        nonlocal depth, max_depth
        depth += 1
        max_depth = max(max_depth, depth)

    def emit(node: ex.Expr):
        nonlocal depth
        if isinstance(node, ex.Num):
            key = node.value.hex()
            if key not in index:
                index[key] = len(consts)
                consts.append(node.value)
            ops.extend((OPCODES["CONST"], index[key]))
            push()
        elif isinstance(node, ex.Var):
            ops.append(OPCODES["VAR"])
            push()
        elif isinstance(node, ex.Neg):
            emit(node.arg)
            ops.append(OPCODES["NEG"])
        elif isinstance(node, ex.Bin):
            emit(node.left)
            emit(node.right)
            ops.append(OPCODES[_BINARY[node.op]])
            depth -= 1
        else:
            for arg in node.args:
                emit(arg)
            ops.append(OPCODES[node.name.upper()])
            depth -= len(node.args) - 1

    emit(expr)
    return tuple(ops), tuple(consts), max_depth


def encode(signal: sig.Signal) -> dict:
    """The fields of ``emdyn_signal`` for ``signal`` (unused ones empty), by name.

    Only emdyn's own signal types have an encoding: the C evaluates it unchecked, and only
    these make one that is sound (a program's constant indices, a table's point count).
    """
    data = dict(_EMPTY)
    if type(signal) is sig.TableSignal:
        data.update(interpolation=INTERPOLATIONS[signal.interpolation], n_points=len(signal.times),
                    times=list(signal.times), values=list(signal.values))
    elif type(signal) is sig.ExpressionSignal:
        ops, consts, depth = to_rpn(signal.expr)
        data.update(kind=SIGNAL_PROGRAM, n_ops=len(ops), ops=list(ops), consts=list(consts),
                    max_stack=STACK_DOUBLES_PER_SLOT * depth)
    else:
        raise TypeError(f"no C encoding of a {type(signal).__name__}; emdyn's signals are TableSignal and "
                        "ExpressionSignal")
    return data
