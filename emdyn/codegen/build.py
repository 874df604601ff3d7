"""Model -> two cached shared libraries: the C runtime and the model's own code.

The runtime (the C files of ``emdyn/runtime``) is the same for every model, so it
is compiled once per emdyn version, compiler and flags into ``libemdyn_runtime.so``; a
model's library holds only its CasADi functions and descriptor. The runtime receives the
descriptor's address at run time, so the two are never linked to each other, and a new
model costs only its own compile: the runtime is a large share of a single build
(benchmarks/README.md, "Design measurements: Runtime library build").
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
from importlib import resources
from pathlib import Path

import casadi
import numpy as np

from emdyn.codegen.cache import feed_text
from emdyn.codegen.compiler import build_shared_library
from emdyn.codegen.emit import generate

#: The C runtime: package data of emdyn.runtime, wherever the package is installed.
RUNTIME_DIR = Path(str(resources.files("emdyn.runtime")))
#: Sources of the runtime library: every .c and .h file directly in emdyn/runtime (the
#: standalone programs, which define main, are in its programs/ folder), so a file added
#: there is built without a list to keep in step.
RUNTIME_FILES = tuple(sorted(p.name for p in RUNTIME_DIR.iterdir() if p.suffix in (".c", ".h") and p.is_file()))
#: Headers a model's generated code includes.
MODEL_HEADERS = ("emdyn_model.h", "signals.h", "rbd.h")

#: The runtime is loop code, not CasADi's straight-line blocks: -O2/-O3 beat the model's -Os
#: there, and -O3 beats -O2 on a large model, whose Schur-complement and rigid-body loops
#: its vectoriser handles (no FP reassociation, so the same steps and the same numbers), at
#: no extra compile time; -march=native gains nothing and would make the cached library
#: non-portable (benchmarks/README.md, "Design measurements: Runtime optimisation level").
RUNTIME_FLAGS = ("-std=c99", "-fPIC", "-shared", "-O3")

log = logging.getLogger("emdyn.codegen")


def _read(names) -> dict:
    return {name: (RUNTIME_DIR / name).read_text() for name in names}


def build_runtime(*, rebuild="auto", cache_dir=None, flags=None, compiler=None):
    """Compile (or find in the cache) the C runtime library (``flags`` default:
    :data:`RUNTIME_FLAGS`)."""
    return build_shared_library(_read(RUNTIME_FILES), name="emdyn_runtime", flags=flags or RUNTIME_FLAGS,
                                cache_dir=cache_dir,
                                rebuild=rebuild, compiler=compiler, logger=log)


def build_model(dae, spec=None, *, rebuild="auto", cache_dir=None, flags=None, compiler=None):
    """Compile the C of ``dae`` (a :class:`~emdyn.model.dae.SymbolicDAE`) with the runtime,
    or find both in the cache. ``flags``, when given, replace the flags of both libraries
    (:data:`RUNTIME_FLAGS` and the compiler's ``DEFAULT_FLAGS``).

    With the ``spec`` the DAE was built from, the model library is keyed by what its C is
    made from (:func:`model_inputs_digest`) and a cache hit generates no C; without it, by
    the generated C's text.

    Returns
    -------
    generated : GeneratedModel or None
        The emitted C; None on a cache hit keyed by the inputs (:func:`generate` makes it).
    runtime, build : BuildResult
        The runtime's and the model's libraries.
    """
    runtime = build_runtime(rebuild=rebuild, cache_dir=cache_dir, flags=flags, compiler=compiler)
    made = []

    def sources():
        made.append(generate(dae))
        return {**_read(MODEL_HEADERS), **made[0].files}

    key = None if spec is None else model_inputs_digest(dae, spec)
    build = build_shared_library(sources, name=f"emdyn_{dae.name}", inputs_key=key, flags=flags,
                                 cache_dir=cache_dir, rebuild=rebuild, compiler=compiler, logger=log)
    return (made[0] if made else None), runtime, build


#: Spec fields that never reach the generated C: where it was read, what was reported.
_NOT_IN_C = ("file", "warnings", "defaults", "dropped")


def model_inputs_digest(dae, spec) -> str:
    """sha256 of everything a model's generated C is made from: emdyn's own code (every
    module of the package and the headers the C includes), the CasADi and numpy versions,
    the spec (every field that reaches the model) and the numbers the model computed from
    it (start state, parameter values: the loop assembly's are numerical), the backend and
    the mode. Two models with one digest emit the same C."""
    h = hashlib.sha256()
    feed_text(h, f"emdyn-model-inputs-1|{code_digest()}|casadi {casadi.__version__}|numpy {np.__version__}")
    _canonical(h, {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec) if f.name not in _NOT_IN_C})
    _canonical(h, (dae.name, dae.mode, dae.backend, dae.states, dae.inputs, dae.parameters.names,
                   np.asarray(dae.parameters.values, dtype=float), dae.output_names, dae.output_units, dae.x0,
                   dae.constraint_rows, dae.loops, dae.nq, dae.joint_blocks))
    return h.hexdigest()


def code_digest() -> str:
    """sha256 of emdyn's Python modules and the runtime headers a model includes.

    Read again whenever one of those files changed (its size or modification time): an
    editable install edited in a running session (a notebook) must not reuse the libraries
    of the code before the edit. The files are only stat'ed otherwise."""
    package = Path(str(resources.files("emdyn")))
    files = sorted(package.rglob("*.py")) + [RUNTIME_DIR / name for name in MODEL_HEADERS]
    signature = tuple((str(f), st.st_mtime_ns, st.st_size) for f, st in ((f, f.stat()) for f in files))
    return _digest_of(package, signature)


@functools.lru_cache(maxsize=4)
def _digest_of(package: Path, signature: tuple) -> str:
    h = hashlib.sha256()
    for path, _, _ in signature:
        path = Path(path)
        feed_text(h, path.relative_to(package).as_posix() if path.is_relative_to(package) else path.name)
        feed_text(h, path.read_bytes().decode("utf-8"))
    return h.hexdigest()


def _canonical(h, obj) -> None:
    """Feed ``obj`` to ``h`` unambiguously: its type and every value exactly (floats by
    their hex form, arrays by their bytes). A type not listed is an error, not a guess."""
    if obj is None or isinstance(obj, (bool, int, str)):
        feed_text(h, f"{type(obj).__name__}:{obj!r}")
    elif isinstance(obj, float):
        feed_text(h, f"float:{obj.hex()}")
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        feed_text(h, f"ndarray:{a.dtype.str}:{a.shape}")
        h.update(a.tobytes())
    elif isinstance(obj, np.generic):
        _canonical(h, obj.item())
    elif isinstance(obj, (tuple, list)):
        feed_text(h, f"{type(obj).__name__}:{len(obj)}")
        for item in obj:
            _canonical(h, item)
    elif isinstance(obj, dict):
        feed_text(h, f"dict:{len(obj)}")
        for key in sorted(obj, key=repr):
            _canonical(h, key)
            _canonical(h, obj[key])
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = dataclasses.fields(obj)
        feed_text(h, f"{type(obj).__module__}.{type(obj).__qualname__}:{len(fields)}")
        for f in fields:
            feed_text(h, f.name)
            _canonical(h, getattr(obj, f.name))
    else:
        raise TypeError(f"internal: no canonical form for a {type(obj).__name__} in a model's inputs")
