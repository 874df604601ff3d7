"""Model -> two cached shared libraries: the C runtime and the model's own code.

The runtime (the C files of ``emdyn/runtime``) is the same for every model, so it
is compiled once per emdyn version, compiler and flags into ``libemdyn_runtime.so``; a
model's library holds only its CasADi functions and descriptor. The runtime receives the
descriptor's address at run time, so the two are never linked to each other, and a new
model costs only its own compile: the runtime is a large share of a single build
(benchmarks/README.md, "Design measurements: Runtime library build").
"""

from __future__ import annotations

import logging
from importlib import resources
from pathlib import Path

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


def build_model(dae, *, rebuild="auto", cache_dir=None, flags=None, compiler=None):
    """Generate the C of ``dae`` (a :class:`~emdyn.model.dae.SymbolicDAE`) and compile it
    (cached by content), with the runtime. ``flags``, when given, replace the flags of both
    libraries (:data:`RUNTIME_FLAGS` and the compiler's ``DEFAULT_FLAGS``).

    Returns
    -------
    generated : GeneratedModel
    runtime, build : BuildResult
        The runtime's and the model's libraries.
    """
    runtime = build_runtime(rebuild=rebuild, cache_dir=cache_dir, flags=flags, compiler=compiler)
    generated = generate(dae)
    sources = {**_read(MODEL_HEADERS), **generated.files}
    build = build_shared_library(sources, name=f"emdyn_{dae.name}", flags=flags, cache_dir=cache_dir,
                                 rebuild=rebuild, compiler=compiler, logger=log)
    return generated, runtime, build
