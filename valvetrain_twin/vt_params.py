"""Valvetrain values of the dynamics YAML as typed ROS parameters of ``sim_node``.

One parameter per numeric leaf of ``valvetrains.<valve>`` (plus the cam event's ``rocker_ratio`` and
``lash_mm`` of ``events.<valve>``), named by its YAML path with dots
(``valvetrains.exhaust.springs.0.preload_n``, ``events.exhaust.lash_mm``) — the name a nested ROS
params file gives it, and the path a ``set`` / CLI ``--set`` override uses. Values stay in the YAML's
units (the key suffix: ``_mm``, ``_n_per_mm``, ``_bar``, ...), exactly as written in the file.

The ranges, open ends, integer kinds and cross-checks are the config schema's
(:mod:`valvetrain_twin.dynamics.schema`, :mod:`valvetrain_twin.cam.schema`): the tables the loaders
validate with, so that the ROS descriptors cannot drift from the checker that validates every change.
A ``FloatingPointRange`` is inclusive: an open end ("> 0") is given as that bound in the range (rclpy
lets the bound itself through) and the loader refuses it with its own reason; the descriptor's
``additional_constraints`` states the exact rule. A bound that follows another value
(``solid_length_mm < free_length_mm``, ``mean_diameter_mm > wire_diameter_mm``,
``pressure_at_opening_bar >= back_pressure_bar``, ``total_coils >= active_coils``: a field's
``lo_key`` / ``hi_key``) cannot be a static range: that end is left open (±inf) and named in the
constraints; the loader checks it.

ROS-free apart from the ``rcl_interfaces`` message types of :func:`descriptor` (imported when called;
no rclpy): :mod:`valvetrain_twin.sim_config` uses it offline, ``ros/sim_node`` through the
``valvetrain_twin.ros.vt_params`` re-export. (It was ``ros/vt_params.py``: sim_config -> ros ->
sim_config was a package cycle.)
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .cam import schema as cam_schema
from .dynamics import schema as dyn_schema
from .schema import Field, field_at
from .units import UNIT_KEYS, UNIT_SUFFIXES, unit_of  # noqa: F401 - re-exported (the units of config keys)

#: keys of the cam event that are valvetrain parameters (the rest of the event is the cam's law)
EVENT_KEYS = ("rocker_ratio", "lash_mm")


@dataclass
class Leaf:
    """One numeric YAML leaf declared as a ROS parameter."""
    name: str                       # ROS parameter name = YAML path
    value: float | int              # as in the YAML (its units)
    integer: bool = False           # an INTEGER parameter (the loader wants a whole number)
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    lo_follows: str = ""            # sibling key the lower bound follows ('' = static bound)
    hi_follows: str = ""
    checked: bool = False           # the loader checks it (False: a key it accepts but does not read)
    extra: str = ""                 # the loader's cross-check that is no range (schema Field.extra)

    @property
    def key(self) -> str:
        return self.name.rsplit(".", 1)[-1]

    def rule(self) -> str:
        """The loader's rule in words, e.g. '> 0 kg and <= 20 kg'."""
        if not self.checked:
            return "not range-checked by the loader"
        u = f" {self.unit}" if self.unit and self.unit not in ("-", "count", "coils") else ""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} " + (self.lo_follows or f"{self.lo:g}{u}"))
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} " + (self.hi_follows or f"{self.hi:g}{u}"))
        rule = " and ".join(parts) or "any finite number"
        return ("a whole number " if self.integer else "finite, ") + rule + (f"; {self.extra}" if self.extra else "")


def numeric_leaves(data: Mapping, valve: str) -> dict[str, float | int]:
    """{YAML path: value} of every numeric (not bool) leaf of ``valvetrains.<valve>`` and of
    ``events.<valve>.rocker_ratio`` / ``lash_mm`` present in ``data``, in file order."""
    out: dict[str, float | int] = {}

    def walk(node: Any, path: str) -> None:
        if isinstance(node, Mapping):
            for k, v in node.items():
                walk(v, f"{path}.{k}")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{path}.{i}")
        elif isinstance(node, (int, float)) and not isinstance(node, bool):
            out[path] = node

    ev = (data.get("events") or {}).get(valve) if isinstance(data.get("events"), Mapping) else None
    if isinstance(ev, Mapping):
        for k in EVENT_KEYS:
            if isinstance(ev.get(k), (int, float)) and not isinstance(ev.get(k), bool):
                out[f"events.{valve}.{k}"] = ev[k]
    vts = data.get("valvetrains")
    if isinstance(vts, Mapping) and valve in vts:
        walk(vts[valve], f"valvetrains.{valve}")
    return out


def schema_field(data: Mapping, path: str) -> Field | None:
    """The schema field of the YAML leaf ``path`` (``valvetrains.<valve>...`` or ``events.<valve>...``)
    of ``data``: the section form (full geometry or ``reduced``; laws or ``lift_table``) is the one
    ``data`` uses. None when the schema has no such key."""
    parts = path.split(".")
    if len(parts) < 3 or parts[0] not in ("valvetrains", "events"):
        return None
    top = data.get(parts[0]) if isinstance(data.get(parts[0]), Mapping) else {}
    sec = top.get(parts[1]) if isinstance(top.get(parts[1]), Mapping) else {}
    if parts[0] == "events":
        form = cam_schema.TABLE_EVENT if "lift_table" in sec else cam_schema.EVENT
    else:
        form = dyn_schema.REDUCED_VALVETRAIN if "reduced" in sec else dyn_schema.VALVETRAIN
    return field_at(form, parts[2:])


def leaf_of(path: str, value: float | int, f: Field | None, leaves: Mapping[str, Any]) -> Leaf:
    """The :class:`Leaf` of YAML leaf ``path`` from its schema field ``f`` (None: unknown, unchecked);
    ``leaves`` gives the value of a sibling that a bound follows."""
    parent, _, key = path.rpartition(".")
    leaf = Leaf(name=path, value=value, unit=unit_of(key), checked=f is not None and f.numeric and f.read)
    if leaf.checked:
        leaf.integer = f.kind == "int"
        leaf.lo_follows, leaf.hi_follows = f.lo_key, f.hi_key
        # a bound that follows a sibling: its value when given (the rule names the sibling either way)
        leaf.lo = leaves.get(f"{parent}.{f.lo_key}", math.nan) if f.lo_key else f.lo
        leaf.hi = leaves.get(f"{parent}.{f.hi_key}", math.nan) if f.hi_key else f.hi
        leaf.lo_open, leaf.hi_open = f.lo_open, f.hi_open
        leaf.extra = f.extra
    leaf.value = int(value) if leaf.integer and float(value).is_integer() else float(value)
    return leaf


def leaves_of(data: Mapping, valve: str) -> list:
    """[Leaf, ...] of ``valvetrains.<valve>`` of ``data`` without loading the valvetrain (the caller
    loads it once, with its typed values: :meth:`valvetrain_twin.sim_config.SimConfig.propose`)."""
    leaves = numeric_leaves(data, valve)
    return [leaf_of(path, value, schema_field(data, path), leaves) for path, value in leaves.items()]


def describe_leaves(data: Mapping, valve: str, load_valvetrain=None):
    """(valvetrain, [Leaf, ...]) for ``valvetrains.<valve>`` of ``data``: loads it once (a bad value
    raises ConfigError); each leaf's range is its schema field's."""
    if load_valvetrain is None:
        from .dynamics.params import load_valvetrain
    vt = load_valvetrain(data, valve=valve)
    leaves = numeric_leaves(data, valve)
    return vt, [leaf_of(path, value, schema_field(data, path), leaves) for path, value in leaves.items()]


def descriptor(leaf: Leaf):
    """``rcl_interfaces/ParameterDescriptor`` of a leaf: type, unit, YAML path, range, the loader's rule."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    unit = f"[{leaf.unit}]" if leaf.unit else "[-]"
    d = ParameterDescriptor(
        name=leaf.name,
        description=f"{leaf.key} {unit}: YAML {leaf.name} (dynamics config); a change is checked by the "
                    f"valvetrain loader and applies from the next block",
        additional_constraints=f"loader: {leaf.rule()}",
        read_only=False)
    lo = leaf.lo if leaf.lo is not None and not leaf.lo_follows else None
    hi = leaf.hi if leaf.hi is not None and not leaf.hi_follows else None
    if leaf.integer:
        d.type = ParameterType.PARAMETER_INTEGER
        if lo is not None or hi is not None:
            d.integer_range = [IntegerRange(from_value=int(math.ceil(lo)) if lo is not None else -2**62,
                                            to_value=int(math.floor(hi)) if hi is not None else 2**62, step=0)]
    else:
        d.type = ParameterType.PARAMETER_DOUBLE
        if lo is not None or hi is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo) if lo is not None else -math.inf,
                                                         to_value=float(hi) if hi is not None else math.inf,
                                                         step=0.0)]
    return d


def with_values(data: Mapping, values: Mapping[str, Any]) -> dict:
    """A deep copy of ``data`` with each ``{YAML path: value}`` written at its (existing) path.
    A path that no longer exists is skipped."""
    out = copy.deepcopy(dict(data))
    for path, value in values.items():
        node: Any = out
        parts = path.split(".")
        ok = True
        for part in parts[:-1]:
            if isinstance(node, Mapping) and part in node:
                node = node[part]
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                ok = False
                break
        last = parts[-1]
        if not ok:
            continue
        if isinstance(node, dict) and last in node:
            node[last] = value
        elif isinstance(node, list) and last.isdigit() and int(last) < len(node):
            node[int(last)] = value
    return out


def paths_touched_by(overrides) -> list[str]:
    """YAML paths (prefixes) written by ``yaml.path=value`` override items (``+`` prefix allowed)."""
    out = []
    for item in overrides or ():
        key = item.split("=", 1)[0].strip().lstrip("+").strip()
        if key:
            out.append(key)
    return out


def under(path: str, prefixes) -> bool:
    """True when ``path`` is one of ``prefixes`` or lies below one of them."""
    return any(path == p or path.startswith(p + ".") for p in prefixes)
