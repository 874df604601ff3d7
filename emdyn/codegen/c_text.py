"""Safe C text from arbitrary strings and numbers.

Names from a spec are validated identifiers, but nothing relies on that here: every
string reaching generated C goes through :func:`c_string` and every symbol through
:func:`c_identifier`, so no comment, string or preprocessor injection is possible.
"""

from __future__ import annotations

import math
import re

from emdyn.runtime.headers import runtime_declarations

_SAFE_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 _.,:;+-=<>()[]{}|~!@#$%^&*/")


def c_string(text: str) -> str:
    """A C string literal with exactly the bytes of ``text`` (UTF-8).

    Only plain printable ASCII passes through; ``"``, ``\\``, ``?`` (trigraphs) and
    every other byte become octal escapes.
    """
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        out.append(ch if ch in _SAFE_CHARS else f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def c_identifier(name: str) -> str:
    """A C identifier made of ``name``: other characters become ``_`` and a leading
    digit gets a ``_`` prefix. (Collisions are the caller's business.)"""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not ident or ident[0].isdigit():
        ident = "_" + ident
    return ident


def c_double(x: float) -> str:
    """Shortest round-tripping C double literal; inf and NaN as expressions of <math.h>."""
    x = float(x)
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    text = repr(x)
    return text if any(c in text for c in ".eE") else text + ".0"


def c_array(ctype: str, name: str, items, fmt) -> str:
    """``static const <ctype> <name>[n] = {...};`` (one dummy element when empty: C99
    forbids empty initialisers; the count stored beside it is 0)."""
    body = ", ".join(fmt(v) for v in items) if len(items) else fmt_zero(ctype)
    return f"static const {ctype} {name}[{max(len(items), 1)}] = {{{body}}};"


def fmt_zero(ctype: str) -> str:
    return "0" if "char" not in ctype else "\"\""


def initializer(struct: str, values: dict, separator: str = ", ") -> str:
    """The C99 designated initialiser ``.field = value, ...`` of the runtime struct
    ``struct``, members in the header's order (values are C text).

    Every member must be given, and only members: a member added to the header without
    its emitter (which C would silently zero) or an emitter's name the header lost is an
    error here, at generation time.
    """
    members = runtime_declarations().struct(struct).names
    missing = [m for m in members if m not in values]
    unknown = [k for k in values if k not in members]
    if missing or unknown:
        raise ValueError(f"initialiser of {struct}: missing members {missing}, unknown members {unknown}")
    return separator.join(f".{m} = {values[m]}" for m in members)
