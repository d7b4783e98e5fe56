"""Valvetrain dynamics (paper section 3): parameters, reduced quantities (eqs 1–9), the 1dof / 2dof /
ohc models, an exact exponential integrator with located contact switches, the incremental Stepper
for the node, batch simulation and speed sweeps. numpy/scipy/numba only, no ROS.

    from valvetrain_twin.dynamics import load_valvetrain, Stepper, simulate, sweep, derived_quantities

The parameters, models and derived quantities load at once; the numba kernels (``Stepper``, the batch
layer ``simulate`` / ``sweep`` / ``SimResult``) load on first use, so that ``valvetrain-twin --help``
and the light commands never import numba (test/test_cli_imports.py).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .derived import derived_quantities
from .models import MODELS, build_model
from .params import Valvetrain, load_valvetrain

if TYPE_CHECKING:  # the lazy names, for type checkers
    from .batch import SimResult, simulate, sweep
    from .stepper import Stepper

#: name -> module of the names loaded on first use (they import the numba kernels)
_LAZY = {"Stepper": "stepper", "SimResult": "batch", "simulate": "batch", "sweep": "batch"}

__all__ = ["MODELS", "SimResult", "Stepper", "Valvetrain", "build_model", "derived_quantities", "load_valvetrain",
           "simulate", "sweep"]


def __getattr__(name: str) -> Any:   # PEP 562
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
