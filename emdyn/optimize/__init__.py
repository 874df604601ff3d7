"""Optimal driver-input design on emdyn's symbolic model (issue 6).

>>> from emdyn.optimize import optimize
>>> plan = optimize("specs/robot3_rest_to_rest.yaml")   # IPOPT on Radau IIA collocation
>>> plan.verify().plot()                                # re-simulated in C, against bounds

A task file (``format: emdyn-task/1``, see :mod:`emdyn.optimize.task`) names a spec and
states horizon, free inputs, limits, boundary conditions and objective.

The package itself is callable, ``emdyn.optimize(task)`` being :func:`optimize`: the
function and this subpackage share the name ``emdyn.optimize``, and importing any
submodule rebinds that attribute of ``emdyn`` to the package, so a plain function there
would be replaced by the module the first time it is used.
"""

import sys
import types

from emdyn.optimize.solve import Plan, SolveReport, optimize
from emdyn.optimize.task import Task, is_task_file, load_task

__all__ = ["optimize", "Plan", "SolveReport", "Task", "load_task", "is_task_file"]


class _CallableModule(types.ModuleType):
    """This package, callable as :func:`optimize`."""

    def __call__(self, task, **kwargs):
        return optimize(task, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
