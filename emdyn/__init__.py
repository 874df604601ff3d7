"""emdyn: electromechanical dynamics of mechanisms driven by DC motors.

Implements the method of "Dynamic simulations of electromechanical robotic systems
driven by DC motors" (the seed paper): DC-motor equivalent circuits (seed Eq. 13-15)
and current-feedback drivers (Eq. 23-24) embedded in a recursive relative-coordinate
multibody formulation (Eq. 1-9, 16), integrated as a DAE by BDF + Newton (Eq. 20-21).

>>> import emdyn
>>> model = emdyn.load("specs/robot3.yaml")       # emdyn.model: spec -> symbolic DAE
>>> sim = emdyn.compile(model)                    # emdyn.codegen + emdyn.runtime: C, cached
>>> res = sim.simulate(3.0)                       # emdyn.sim: the whole time loop in C

The stages are the packages, lowest first: ``errors``, ``spec``, ``mechanics`` and
``electrical``, ``model``, ``runtime``, ``codegen``, ``sim``, then ``analysis``,
``studies`` and ``optimization``, ``viz``, ``cli``. Each imports only from the stages
before it. The names here are loaded on first use: ``import emdyn`` does not import
CasADi or matplotlib.
"""

import importlib

from emdyn._version import __version__
from emdyn.errors import (
    AssemblyError,
    ComparisonError,
    CompileError,
    EmdynError,
    ExpressionError,
    OptimizationError,
    SimulationError,
    SpecError,
    SpecIssue,
)

#: Public functions and classes of the stages, by name: (module, attribute).
_PUBLIC = {
    "load": ("emdyn.model", "load"),
    "Model": ("emdyn.model", "Model"),
    "compile": ("emdyn.sim", "compile"),
    "Simulator": ("emdyn.sim", "Simulator"),
    "Result": ("emdyn.sim", "Result"),
    "linearize": ("emdyn.analysis", "linearize"),
    "equilibrium": ("emdyn.analysis", "equilibrium"),
    "modes": ("emdyn.analysis", "modes"),
    "compare": ("emdyn.studies", "compare"),
    "optimize": ("emdyn.optimization", "optimize"),
}

#: The stage packages, importable as attributes (``emdyn.viz.plot_result``).
_STAGES = ("spec", "mechanics", "electrical", "model", "runtime", "codegen", "sim", "analysis", "studies",
           "optimization", "viz", "cli")

__all__ = [*_PUBLIC, "EmdynError", "SpecError", "SpecIssue", "ExpressionError", "CompileError", "SimulationError",
           "ComparisonError", "OptimizationError", "AssemblyError", "__version__"]


def __getattr__(name):
    if name in _STAGES:
        return importlib.import_module(f"emdyn.{name}")  # the import sets the attribute
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'emdyn' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC) | set(_STAGES))
