"""Optimal driver-input design on emdyn's symbolic model (issue 6).

>>> from emdyn.optimize import optimize
>>> plan = optimize("specs/robot3_rest_to_rest.yaml")   # IPOPT on Radau IIA collocation
>>> plan.verify().plot()                                # re-simulated in C, against bounds

A task file (``format: emdyn-task/1``, see :mod:`emdyn.optimize.task`) names a spec and
states horizon, free inputs, limits, boundary conditions and objective.
"""

from emdyn.optimize.solve import Plan, SolveReport, optimize
from emdyn.optimize.task import Task, is_task_file, load_task

__all__ = ["optimize", "Plan", "SolveReport", "Task", "load_task", "is_task_file"]
