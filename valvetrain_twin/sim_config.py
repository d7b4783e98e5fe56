"""What ``sim_node`` runs besides the dynamics, without ROS: its configuration rules and its block batching.

:class:`SimConfig` — the node's valvetrain configuration and the precedence of its parameters:
``config_file`` (the dynamics YAML, '' = the shipped one), ``valve``, ``model``, ``spacing_deg``
[cam deg] and ``set`` (``yaml.path=value`` overrides, as the CLI's ``--set``), plus the typed
valvetrain parameters (one per numeric leaf of ``valvetrains.<valve>`` and the event's
``rocker_ratio`` / ``lash_mm``, :mod:`valvetrain_twin.vt_params`, named by YAML path, in the
YAML's units). Precedence: YAML < ``set`` < typed values set explicitly; a ``set`` item added or
changed later wins over a typed value at or below its path (the later write); a new ``valve`` or
``config_file`` reads the section anew and drops the explicit typed values, and cannot carry typed
values in the same change. :meth:`SimConfig.propose` checks a change by loading the valvetrain it
gives (the loader's one-line reason on refusal, :class:`~valvetrain_twin.errors.ConfigError`);
:meth:`SimConfig.commit` makes an accepted one the configuration in force.

:class:`BlockBatcher` — sample rows in, blocks out: a block is sent once it holds ``min_samples``
rows or its first row waited ``max_delay_s`` [s wall], in parts of at most ``max_samples`` rows;
non-finite rows are dropped and counted (never published).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .config import check_config_path, load_config
from .dynamics import load_valvetrain
from .dynamics.models import model_names
from .dynamics.stepper import SPACING_RANGE_DEG
from .errors import ConfigError
from . import vt_params

#: the node parameters that select the valvetrain and the dynamics (all may change at runtime)
RECONF = ("config_file", "valve", "model", "spacing_deg", "set")


@dataclass
class Proposal:
    """An accepted change, to :meth:`SimConfig.commit`: the valvetrain it gives, its config path,
    the node parameters and explicit typed values after it, and the typed leaves when the section
    was read anew (None: the same leaves), and its derived quantities when computed with the check."""

    valvetrain: Any
    path: Any
    cfg: dict
    typed: dict
    leaves: list | None
    derived: dict | None = None     # its derived quantities, when the check computed them (sim_node)


class SimConfig:
    """The configuration in force and its precedence rules (see module docstring).

    ``cfg``: the five :data:`RECONF` values; ``typed``: explicit typed values given at start
    ({YAML path: value}, e.g. from a params file); ``roots``: folders a runtime ``config_file`` may be
    in (:func:`valvetrain_twin.config.config_roots`). Raises ConfigError for a bad start.
    """

    def __init__(self, cfg: dict, roots: Sequence[str] = ()):
        self.cfg = {k: cfg[k] for k in RECONF}
        self.cfg["set"] = list(self.cfg["set"])
        self.roots = list(roots)
        check_model(self.cfg["model"])
        self.data, self.path = load_config(self.cfg["config_file"] or None, _items(self.cfg["set"]))
        self.valvetrain, leaves = vt_params.describe_leaves(self.data, self.cfg["valve"], load_valvetrain)
        self.leaves = {leaf.name: leaf for leaf in leaves}
        self.typed: dict = {}

    def start_typed(self, typed: dict) -> None:
        """Explicit typed values of the start (params file / ``-p``): checked by the loader like any change."""
        if typed:
            self.valvetrain = load_valvetrain(vt_params.with_values(self.data, typed), valve=self.cfg["valve"])
            self.typed = dict(typed)

    def propose(self, changes: dict, typed: dict) -> Proposal | None:
        """Check a change of node parameters (``changes``, keys of :data:`RECONF`) and typed values
        (``typed``); None when it touches neither. Raises ConfigError with the reason to refuse it."""
        changes = {k: v for k, v in changes.items() if k in RECONF}
        typed = {k: v for k, v in typed.items() if k in self.leaves}
        if not changes and not typed:
            return None
        new = {**self.cfg, **changes}
        new["set"] = list(new["set"])
        if typed and (new["valve"] != self.cfg["valve"] or new["config_file"] != self.cfg["config_file"]):
            raise ConfigError("change valve / config_file alone: its valvetrain parameters are declared anew from "
                              f"the YAML; then set {', '.join(sorted(typed))}")
        check_model(new["model"])
        check_spacing(new["spacing_deg"])
        over = self.next_typed(new, typed)
        if new["config_file"] and new["config_file"] != self.cfg["config_file"]:
            # a runtime change may come from anyone on the domain: only files under the allowed roots
            check_config_path(new["config_file"], self.roots)
        data, path = load_config(new["config_file"] or None, _items(new["set"]))
        leaves = None
        if changes:  # the section may have changed: its leaves (and their ranges) anew
            leaves = vt_params.leaves_of(data, new["valve"])
            names = {leaf.name for leaf in leaves}
            over = {k: v for k, v in over.items() if k in names}
        vt = load_valvetrain(vt_params.with_values(data, over), valve=new["valve"])
        return Proposal(vt, path, new, over, leaves)

    def next_typed(self, new: dict, typed: dict) -> dict:
        """Explicit typed values after a change to ``new`` with ``typed`` (the precedence rules)."""
        if new["valve"] != self.cfg["valve"] or new["config_file"] != self.cfg["config_file"]:
            return {}
        fresh = [o for o in new["set"] if o not in self.cfg["set"]]
        prefixes = vt_params.paths_touched_by(fresh)
        over = {k: v for k, v in self.typed.items() if not vt_params.under(k, prefixes)}
        over.update(typed)
        return over

    def commit(self, p: Proposal) -> None:
        """Make an accepted :class:`Proposal` the configuration in force."""
        self.cfg, self.path, self.valvetrain, self.typed = p.cfg, p.path, p.valvetrain, p.typed
        if p.leaves is not None:
            self.leaves = {leaf.name: leaf for leaf in p.leaves}

    def effective(self, name: str):
        """The effective value of typed leaf ``name``: the explicit one, else YAML + set."""
        return self.typed.get(name, self.leaves[name].value)


def check_model(model: str) -> None:
    if model not in model_names():
        raise ConfigError(f"model {model!r} unknown: choose one of {', '.join(model_names())}")


def check_spacing(sp: float) -> None:
    lo, hi = SPACING_RANGE_DEG
    if not (isinstance(sp, (int, float)) and math.isfinite(sp) and lo <= sp <= hi):  # a ROS range lets NaN pass
        raise ConfigError(f"spacing_deg = {sp!r}: must be a finite number >= {lo:g} and <= {hi:g} cam deg")


def _items(overrides) -> list[str]:
    return [o for o in overrides if o.strip()]


@dataclass
class BlockBatcher:
    """Rows in, blocks out (see module docstring). Times are wall seconds given by the caller."""

    min_samples: int = 1024
    max_samples: int = 16384
    max_delay_s: float = 0.005
    dropped_nonfinite: int = 0
    #: keep the rows added since the last :meth:`take_fresh` (for in-process consumers that get every
    #: crank message's samples at once while the blocks go out less often)
    track_fresh: bool = False
    _parts: list = field(default_factory=list)
    _n: int = 0
    _since: float = 0.0
    _fresh: list = field(default_factory=list)

    def add(self, block: np.ndarray, now: float) -> list[np.ndarray]:
        """Add rows; returns the blocks due now (possibly none). Non-finite rows are dropped."""
        if not np.isfinite(block).all():
            good = np.isfinite(block).all(axis=1)
            self.dropped_nonfinite += int((~good).sum())
            block = block[good]
        if not len(block):
            return []
        if not self._parts:
            self._since = now
        self._parts.append(block)
        if self.track_fresh:
            self._fresh.append(block)
        self._n += len(block)
        if self._n >= self.min_samples or now - self._since >= self.max_delay_s:
            return self.flush()
        return []

    @property
    def pending(self) -> int:
        """Rows waiting to be sent."""
        return self._n

    def due(self, now: float) -> bool:
        """Rows are pending and the first waited ``max_delay_s``."""
        return bool(self._parts) and now - self._since >= self.max_delay_s

    def due_at(self) -> float:
        """When the pending rows are due [s, the clock of ``add``'s ``now``]; inf when none are pending.
        (1 µs late, so that :meth:`due` holds then despite the rounding of ``now − since``.)"""
        return self._since + self.max_delay_s + 1e-6 if self._parts else math.inf

    def pending_span(self, column: int) -> float:
        """Last minus first value of ``column`` over the pending rows (0 when none)."""
        if not self._parts:
            return 0.0
        return float(self._parts[-1][-1, column] - self._parts[0][0, column])

    def take_fresh(self) -> np.ndarray | None:
        """The rows added since the last call, in order (None when none), whether flushed or not."""
        if not self._fresh:
            return None
        rows = self._fresh[0] if len(self._fresh) == 1 else np.concatenate(self._fresh)
        self._fresh = []
        return rows

    def flush(self) -> list[np.ndarray]:
        """Every pending row, in parts of at most ``max_samples`` rows."""
        if not self._parts:
            return []
        block = self._parts[0] if len(self._parts) == 1 else np.concatenate(self._parts)
        self._parts, self._n = [], 0
        return [block[s:s + self.max_samples] for s in range(0, len(block), self.max_samples)]

    def clear(self) -> None:
        """Drop the pending rows (after a failed step: they are not followed by what they led to)."""
        self._parts, self._n, self._fresh = [], 0, []


__all__ = ["SimConfig", "Proposal", "BlockBatcher", "RECONF", "check_model", "check_spacing"]
