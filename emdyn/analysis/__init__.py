"""Analysis of a model about an operating point: static equilibrium, exact linearization
(A, B, C, D in minimal coordinates) and the modes of the linear model."""

from emdyn.analysis.equilibrium import equilibrium
from emdyn.analysis.linear import LinearModel, linearize
from emdyn.analysis.modal import Mode, modes

__all__ = ["equilibrium", "linearize", "LinearModel", "modes", "Mode"]
