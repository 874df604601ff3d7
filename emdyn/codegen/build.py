"""Model -> compiled shared library in the cache (generated C + the C runtime)."""

from __future__ import annotations

import logging
from pathlib import Path

from emdyn.codegen.compiler import build_shared_library
from emdyn.codegen.emit import generate

RUNTIME_DIR = Path(__file__).resolve().parent.parent / "runtime"
#: The runtime's sources, all compiled into every model library.
RUNTIME_FILES = ("bdf.c", "bdf.h", "signals.c", "signals.h", "simulate.c", "simulate.h", "emdyn_model.h")

log = logging.getLogger("emdyn.codegen")


def runtime_sources() -> dict:
    """File name -> text of the C runtime shipped with emdyn."""
    return {name: (RUNTIME_DIR / name).read_text() for name in RUNTIME_FILES}


def build_model(model, *, rebuild="auto", cache_dir=None, flags=None, compiler=None):
    """Generate ``model``'s C and compile it with the runtime (cached by content).

    Returns
    -------
    generated : GeneratedModel
    build : BuildResult
    """
    generated = generate(model)
    sources = {**runtime_sources(), **generated.files}
    result = build_shared_library(sources, name=f"emdyn_{model.name}", flags=flags, cache_dir=cache_dir,
                                  rebuild=rebuild, compiler=compiler, logger=log)
    return generated, result
