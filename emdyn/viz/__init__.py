"""Every figure and animation of emdyn, drawn with matplotlib.

Importing a module here changes nothing of matplotlib's configuration (its own backend
choice applies: Agg where there is no display). The names below are loaded on first use,
so that :mod:`emdyn.viz.options` (what the command line offers) costs no matplotlib import.
"""

import importlib

#: name: (module, attribute)
_PUBLIC = {
    "plot_result": ("emdyn.viz.results", "plot_result"),
    "plot_plan": ("emdyn.viz.plan", "plot_plan"),
    "plot_mode_shapes": ("emdyn.viz.modes", "plot_mode_shapes"),
    "write_comparison_figures": ("emdyn.viz.compare", "write_figures"),
    "animate": ("emdyn.viz.animation", "animate"),
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'emdyn.viz' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
