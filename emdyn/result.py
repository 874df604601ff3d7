"""Result of one simulation: named signals in SI units (DESIGN.md's results contract)."""

from __future__ import annotations

import difflib
import io
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SolverInfo:
    """How a result was computed: status, tolerances and the integrator's counters."""

    status: str
    message: str
    rtol: float
    atol: tuple
    stats: dict
    model_seconds: float = float("nan")
    total_seconds: float = float("nan")


@dataclass(frozen=True)
class Result:
    """Time histories of a model's states and outputs.

    Signals are named ``<element>.<quantity>`` (``j1.q``, ``m1.i``, ``tip.x``,
    ``energy.kinetic``...). ``result["m1.i"]`` is an array over ``result.t``.

    Attributes
    ----------
    model : str
    mode : {"motor", "ideal"}
    t : ndarray
        Output times [s].
    x, xd : ndarray
        States and their derivatives, shape (len(t), nx), columns ``state_names``.
    y : ndarray
        Outputs, shape (len(t), ny), columns ``output_names``.
    solver : SolverInfo
    complete : bool
        False for the partial result of a failed run.
    """

    model: str
    mode: str
    t: np.ndarray
    state_names: tuple
    x: np.ndarray
    xd: np.ndarray
    output_names: tuple
    output_units: tuple
    y: np.ndarray
    solver: SolverInfo
    complete: bool = True
    driven_joints: tuple = ()
    _index: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        index = {n: ("y", i) for i, n in enumerate(self.output_names)}
        for i, n in enumerate(self.state_names):
            index.setdefault(n, ("x", i))
            index[f"der({n})"] = ("xd", i)
        object.__setattr__(self, "_index", index)

    @property
    def names(self) -> tuple:
        """Every signal name (outputs, then states not among them, then ``der(state)``)."""
        return tuple(self._index)

    def __contains__(self, name) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            where, i = self._index[name]
        except KeyError:
            close = difflib.get_close_matches(name, self._index, n=3, cutoff=0.5)
            hint = f"; did you mean {close}?" if close else ""
            raise KeyError(f"no signal '{name}' in the result of '{self.model}'{hint} "
                           f"(see result.names for all {len(self._index)})") from None
        return getattr(self, where)[:, i]

    def unit(self, name: str) -> str:
        """SI unit of a signal."""
        where, i = self._index[name]
        if where == "y":
            return self.output_units[i]
        return ""

    def to_csv(self, path=None) -> str:
        """CSV with header ``t,<outputs...>`` (outputs cover every state); written to
        ``path`` if given. Returns the text."""
        buf = io.StringIO()
        buf.write(",".join(["t", *self.output_names]) + "\n")
        data = np.column_stack([self.t, self.y]) if len(self.t) else np.zeros((0, 1 + len(self.output_names)))
        np.savetxt(buf, data, delimiter=",", fmt="%.17g")
        text = buf.getvalue()
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
        return text

    def to_npz(self, path) -> None:
        """Save ``t``, ``x``, ``xd``, ``y`` and the names to a numpy ``.npz``."""
        np.savez(path, t=self.t, x=self.x, xd=self.xd, y=self.y, state_names=np.array(self.state_names),
                 output_names=np.array(self.output_names), output_units=np.array(self.output_units))

    def plot(self, names=None, path=None):
        """Figure of the given signals (default: joint angles, currents, torques, voltages)."""
        from emdyn.plot import plot_result

        return plot_result(self, names=names, path=path, driven_joints=self.driven_joints)
