"""Studies made of several simulations of one spec: the seed's motor-against-ideal-torque
comparison."""

from emdyn.studies.comparison import Comparison, compare

__all__ = ["compare", "Comparison"]
