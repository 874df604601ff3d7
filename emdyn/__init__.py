"""emdyn: electromechanical dynamics of mechanisms driven by DC motors.

Implements the method of "Dynamic simulations of electromechanical robotic systems
driven by DC motors" (the seed paper): DC-motor equivalent circuits (seed Eq. 13-15)
and current-feedback drivers (Eq. 23-24) embedded in a recursive relative-coordinate
multibody formulation (Eq. 1-9, 16), integrated as a DAE by BDF + Newton (Eq. 20-21).

>>> import emdyn
>>> model = emdyn.load("specs/robot3.yaml")
"""

from emdyn.errors import (
    ComparisonError, CompileError, EmdynError, ExpressionError, OptimizationError, SimulationError, SpecError, SpecIssue,
)
from emdyn.mechanics.assembly import AssemblyError

__version__ = "0.1.0"

__all__ = ["load", "Model", "optimize", "linearize", "EmdynError", "SpecError", "SpecIssue", "ExpressionError", "CompileError",
           "SimulationError", "ComparisonError", "OptimizationError", "AssemblyError", "__version__"]


def load(path, *, mode=None, backend="auto"):
    """Load a spec file and build its symbolic model.

    Parameters
    ----------
    path : str or Path
        YAML spec (``format: emdyn/1``).
    mode : {"motor", "ideal"}, optional
        Override the spec's mode: ``ideal`` replaces motors by their commanded torque.
    backend : {"auto", "symbolic", "kernel"}
        Code generation: all CasADi C (``symbolic``), or the mechanism evaluated by the C
        rigid-body kernel and the rest by CasADi (``kernel``); ``auto`` takes the kernel
        for loop-free trees of 12 or more DOF.

    Returns
    -------
    Model

    Raises
    ------
    SpecError
        Every problem of the spec, with file, line and field.
    """
    from emdyn.model import Model
    from emdyn.spec.loader import load_spec

    return Model(load_spec(path, mode=mode), backend=backend)


def __getattr__(name):
    # lazy: importing emdyn must not pull in CasADi until a model is built
    if name == "Model":
        from emdyn.model import Model

        return Model
    if name == "optimize":
        import emdyn.optimize as optimize_package  # the package is callable: emdyn.optimize(task) -> Plan

        return optimize_package
    if name == "linearize":
        from emdyn.linearize import linearize

        return linearize
    raise AttributeError(f"module 'emdyn' has no attribute {name!r}")
