"""A model's input signals as C data: ``static const emdyn_signal`` definitions.

The fields are those :func:`emdyn.runtime.signal_code.encode` fills, written with C99
designated initialisers in the member order of signals.h.
"""

from __future__ import annotations

from emdyn.codegen.c_text import c_double
from emdyn.runtime.headers import runtime_declarations
from emdyn.runtime.signal_code import encode

#: Array members of ``emdyn_signal`` and their C element types.
_ARRAYS = {"times": "double", "values": "double", "ops": "int", "consts": "double"}


def signal_to_c(signal, name: str) -> str:
    """C99 definition ``static const emdyn_signal <name>`` with its data arrays.

    Parameters
    ----------
    signal : emdyn.electrical.signals.Signal
    name : str
        A C identifier; the arrays are named ``<name>_times`` etc.

    Returns
    -------
    str
        Source text; needs ``#include "signals.h"`` before it.
    """
    if not (name.isidentifier() and name.isascii()):
        raise ValueError(f"not a C identifier: {name!r}")
    data = encode(signal)
    lines, values = [], {}
    for field in runtime_declarations().struct("emdyn_signal").names:
        if field in _ARRAYS:
            items = data[field]
            if not items:
                values[field] = "0"  # C99 forbids empty initialisers; a null pointer is unused
                continue
            fmt = c_double if _ARRAYS[field] == "double" else str
            lines.append(f"static const {_ARRAYS[field]} {name}_{field}[{len(items)}] = "
                         f"{{{', '.join(fmt(x) for x in items)}}};")
            values[field] = f"{name}_{field}"
        else:
            values[field] = str(int(data[field]))
    body = ", ".join(f".{field} = {value}" for field, value in values.items())
    lines.append(f"static const emdyn_signal {name} = {{{body}}};")
    return "\n".join(lines) + "\n"
