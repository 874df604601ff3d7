"""Optimal driver inputs on emdyn's symbolic model: direct collocation with IPOPT.

>>> import emdyn
>>> plan = emdyn.optimize("specs/robot3_rest_to_rest.yaml")   # Radau IIA collocation
>>> check = plan.verify()                                      # re-simulated in C, against bounds

A task file (``format: emdyn-task/1``, see :mod:`emdyn.optimization.task`) names a spec and
states horizon, free inputs, limits, boundary conditions and objective.
"""

from emdyn.optimization.solve import Plan, SolveReport, optimize
from emdyn.optimization.task import Task, is_task_file, load_task

__all__ = ["optimize", "Plan", "SolveReport", "Task", "load_task", "is_task_file"]
