"""The symbolic model: builder passes from a spec to the frozen DAE
``F(t, x, x', p, u) = 0`` and its outputs (:mod:`emdyn.model.passes`,
:mod:`emdyn.model.dae`), the named parameters ``p``, and the :class:`Model` a user holds."""

from emdyn.model.dae import SymbolicDAE
from emdyn.model.model import Model, load
from emdyn.model.states import InputInfo, StateInfo

__all__ = ["load", "Model", "SymbolicDAE", "StateInfo", "InputInfo"]
