"""The ``camshaft:`` section of a config: the engine's lobes, their phase from the firing order, each
lobe's valvetrain (a shared definition of ``valvetrains:`` / ``events:`` with per-lobe overrides) and
the shaft (docs/camshaft.md, the shipped ``config/camshaft/dmu_qsk19.yaml``).

A camshaft file may name a ``base_config`` (path relative to the file): its ``engine:``, ``events:`` and
``valvetrains:`` sections are read first and the camshaft file's own sections of those names are merged
over them (mapping by mapping). ``--set`` overrides apply to the merged document, e.g.
``--set camshaft.lobes.c3_exhaust.model=ohc`` or ``--set camshaft.shaft.diameter_mm=55``.

Phase: a four-stroke engine with z cylinders fires every 720/z crank degrees in the order
``firing_order``; the cylinder at place p (0-based) of the order fires p·720/z crank degrees after
cylinder 1, so its lobes turn δ = p·720/z / 2 cam degrees behind cylinder 1's (the 2:1 cam). A lobe's
cam event (``events.<valvetrain>``) is given in its own cylinder's crank angle (0 = its firing TDC).
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..config import (apply_overrides, brepr, check_keys, check_number, default_config_path, did_you_mean,
                      get_section, load_yaml)
from ..dynamics import load_valvetrain
from ..dynamics.models import model_names
from ..errors import ConfigError
from .chain import TorsionChain, build_chain
from .coupled import Camshaft, Lobe

#: the shipped camshaft layout (relative to config/)
DEFAULT_CAMSHAFT_CONFIG = "camshaft/dmu_qsk19.yaml"
MAX_LOBES = 64
TOP_KEYS = ("description", "model", "firing_order", "drive", "shaft", "lobe_defaults", "lobes")
DRIVE_KEYS = ("position_mm", "stiffness_n_m_per_rad")
SHAFT_KEYS = ("shear_modulus_gpa", "density_kg_m3", "diameter_mm", "bore_mm", "damping_ratio")
LOBE_KEYS = ("cylinder", "valvetrain", "position_mm", "model", "inertia_kg_m2", "overrides", "event_overrides")
DEFAULT_KEYS = ("inertia_kg_m2",)


def _merge(base: dict, over: Mapping) -> dict:
    """``base`` with ``over`` merged in, mapping by mapping (``over`` wins; lists and values replaced)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_camshaft_config(path: str | os.PathLike | None, overrides=None) -> tuple[dict, Path]:
    """Read a camshaft file (default: the shipped DMU layout), merge its ``base_config`` under it and apply
    the ``--set`` overrides. Returns (document, path)."""
    p = Path(path) if path else default_config_path(DEFAULT_CAMSHAFT_CONFIG)
    doc = load_yaml(p)
    if "camshaft" not in doc:
        raise ConfigError(f"config file {str(p)!r} has no camshaft: section",
                          f"give a camshaft layout, e.g. config/{DEFAULT_CAMSHAFT_CONFIG}", path="camshaft")
    base = doc.pop("base_config", None)
    if base is not None:
        if not isinstance(base, str) or not base.strip():
            raise ConfigError(f"base_config = {brepr(base)}: expected the path of a config file", path="base_config")
        bp = (p.parent / base) if not os.path.isabs(base) else Path(base)
        if bp.resolve() == p.resolve():
            raise ConfigError(f"base_config {base!r} names the camshaft file itself", path="base_config")
        bdoc = load_yaml(bp)
        if "camshaft" in bdoc or "base_config" in bdoc:
            raise ConfigError(f"base_config {base!r} has its own camshaft:/base_config: (one level only)",
                              path="base_config")
        doc = _merge(bdoc, doc)
    return apply_overrides(doc, overrides), p


def firing_offsets_crank_deg(firing_order: Any, cylinders: int, path: str) -> dict[int, float]:
    """{cylinder: crank offset [deg] behind cylinder 1} of an evenly fired four-stroke engine."""
    if not isinstance(firing_order, list) or not firing_order:
        raise ConfigError(f"{path} = {brepr(firing_order)}: expected a list of cylinder numbers", path=path)
    bad = [c for c in firing_order if isinstance(c, bool) or not isinstance(c, int)]
    if bad:
        raise ConfigError(f"{path} = {brepr(firing_order)}: cylinder numbers must be whole numbers", path=path)
    if sorted(firing_order) != list(range(1, cylinders + 1)):
        raise ConfigError(f"{path} = {brepr(firing_order)} is not a permutation of the cylinders 1..{cylinders} "
                          "(each cylinder exactly once)", "list every cylinder once, e.g. [1, 5, 3, 6, 2, 4]",
                          path=path)
    if firing_order[0] != 1:
        raise ConfigError(f"{path} = {brepr(firing_order)}: must start with cylinder 1 (the phase reference)",
                          path=path)
    step = 720.0 / cylinders
    return {c: p * step for p, c in enumerate(firing_order)}


def _num(sec: Mapping, key: str, path: str, default=None, **kw) -> float:
    if key not in sec:
        if default is None:
            raise ConfigError(f"{path}.{key}: required value is missing", path=f"{path}.{key}")
        return float(default)
    return check_number(sec[key], f"{path}.{key}", **kw)


def build_camshaft(doc: Mapping, spacing_deg: float = 0.25, max_step_deg: float = 0.25, coupling_samples: int = 1,
                   feedback: bool = True, rigid: bool = False, model: str | None = None) -> Camshaft:
    """The coupled :class:`~.coupled.Camshaft` of a config document (see the module doc).
    ``model`` replaces every lobe's model; ``rigid``: no chain (the single-lobe twin's rigid shaft)."""
    cs = get_section(doc, "camshaft", "")
    check_keys(cs, TOP_KEYS, "camshaft", required=("shaft", "lobes"))
    eng = doc.get("engine") if isinstance(doc.get("engine"), Mapping) else {}
    cyl = eng.get("cylinders")
    if cyl is None:
        raise ConfigError("engine.cylinders: required for a camshaft layout", path="engine.cylinders")
    cyl = int(check_number(cyl, "engine.cylinders", lo=1, hi=24, integer=True))
    strokes = eng.get("strokes", 4)
    if strokes != 4:
        raise ConfigError(f"engine.strokes = {brepr(strokes)}: the camshaft layout needs a four-stroke engine (2:1 cam)",
                          path="engine.strokes")
    fpath = "camshaft.firing_order" if "firing_order" in cs else "engine.firing_order"
    fo = cs.get("firing_order", eng.get("firing_order"))
    if fo is None:
        raise ConfigError("engine.firing_order: required for a camshaft layout", path="engine.firing_order")
    offsets = firing_offsets_crank_deg(fo, cyl, fpath)
    default_model = model or cs.get("model", "1dof")
    names = model_names()
    if default_model not in names:
        raise ConfigError(f"camshaft.model = {brepr(default_model)}: unknown model{did_you_mean(str(default_model), names)}",
                          f"choose one of: {', '.join(names)}", path="camshaft.model")
    sh = get_section(cs, "shaft", "camshaft")
    check_keys(sh, SHAFT_KEYS, "camshaft.shaft", required=("diameter_mm",))
    G = _num(sh, "shear_modulus_gpa", "camshaft.shaft", 80.0, lo=1.0, hi=500.0, unit="GPa") * 1e9
    rho = _num(sh, "density_kg_m3", "camshaft.shaft", 7850.0, lo=500.0, hi=25000.0, unit="kg/m^3")
    d = _num(sh, "diameter_mm", "camshaft.shaft", lo=5.0, hi=500.0, unit="mm") * 1e-3
    bore = _num(sh, "bore_mm", "camshaft.shaft", 0.0, lo=0.0, hi=d * 1e3, hi_open=True, unit="mm") * 1e-3
    zeta = _num(sh, "damping_ratio", "camshaft.shaft", 0.0, lo=0.0, hi=1.0)
    dr = get_section(cs, "drive", "camshaft", required=False)
    check_keys(dr, DRIVE_KEYS, "camshaft.drive")
    drive_pos = _num(dr, "position_mm", "camshaft.drive", 0.0, lo=-1e4, hi=1e4, unit="mm") * 1e-3
    kdrive = None
    if "stiffness_n_m_per_rad" in dr:
        kdrive = check_number(dr["stiffness_n_m_per_rad"], "camshaft.drive.stiffness_n_m_per_rad", lo=0.0,
                              lo_open=True, unit="N·m/rad")
    dflt = get_section(cs, "lobe_defaults", "camshaft", required=False)
    check_keys(dflt, DEFAULT_KEYS, "camshaft.lobe_defaults")
    j_default = _num(dflt, "inertia_kg_m2", "camshaft.lobe_defaults", 0.0, lo=0.0, hi=10.0, unit="kg·m²")
    lobes_sec = get_section(cs, "lobes", "camshaft")
    if not lobes_sec:
        raise ConfigError("camshaft.lobes: no lobes given", path="camshaft.lobes")
    if len(lobes_sec) > MAX_LOBES:
        raise ConfigError(f"camshaft.lobes: {len(lobes_sec)} lobes, more than {MAX_LOBES}", path="camshaft.lobes")
    vts_defined = get_section(doc, "valvetrains", "")
    cache: dict = {}
    lobes = []
    for name, sec in lobes_sec.items():
        p = f"camshaft.lobes.{name}"
        if not isinstance(sec, Mapping):
            raise ConfigError(f"{p}: expected a mapping, found {type(sec).__name__} {brepr(sec)}", path=p)
        check_keys(sec, LOBE_KEYS, p, required=("cylinder", "valvetrain", "position_mm"))
        c = int(check_number(sec["cylinder"], f"{p}.cylinder", lo=1, hi=cyl, integer=True))
        vname = sec["valvetrain"]
        if not isinstance(vname, str) or vname not in vts_defined:
            raise ConfigError(f"{p}.valvetrain = {brepr(vname)}: no such valvetrain"
                              f"{did_you_mean(str(vname), vts_defined.keys()) if isinstance(vname, str) else ''}",
                              f"defined in valvetrains: {', '.join(map(str, vts_defined))}", path=f"{p}.valvetrain")
        lm = model or sec.get("model", default_model)
        if lm not in names:
            raise ConfigError(f"{p}.model = {brepr(lm)}: unknown model{did_you_mean(str(lm), names)}",
                              f"choose one of: {', '.join(names)}", path=f"{p}.model")
        pos = check_number(sec["position_mm"], f"{p}.position_mm", lo=-1e4, hi=1e4, unit="mm") * 1e-3
        jl = _num(sec, "inertia_kg_m2", p, j_default, lo=0.0, hi=10.0, unit="kg·m²")
        ov = sec.get("overrides") or {}
        eov = sec.get("event_overrides") or {}
        for k, v in (("overrides", ov), ("event_overrides", eov)):
            if not isinstance(v, Mapping):
                raise ConfigError(f"{p}.{k}: expected a mapping of valvetrain keys, found {brepr(v)}", path=f"{p}.{k}")
        vt = _lobe_valvetrain(doc, vname, name, ov, eov, p, cache)
        lobes.append(Lobe(name=str(name), vt=vt, model=lm, offset=math.radians(offsets[c] / 2.0), cylinder=c,
                          valve=vname, position=pos, inertia=jl))
    chain: TorsionChain | None = None
    if not rigid:
        chain = build_chain(np.array([lb.position for lb in lobes]), drive_pos, np.array([lb.inertia for lb in lobes]),
                            G, rho, d, bore, zeta, kdrive)
    return Camshaft(lobes, chain, spacing_deg, max_step_deg, coupling_samples, feedback)


def _lobe_valvetrain(doc, vname: str, lobe: str, ov: Mapping, eov: Mapping, path: str, cache: dict):
    """The lobe's Valvetrain: the shared definition (one object for every lobe without overrides) or the
    definition with the lobe's overrides merged over ``valvetrains.<vname>`` / ``events.<vname>``."""
    if not ov and not eov:
        if vname not in cache:
            cache[vname] = load_valvetrain(doc, vname)
        return cache[vname]
    d2 = dict(doc)
    key = f"{vname}@{lobe}"
    d2["valvetrains"] = dict(doc["valvetrains"])
    d2["valvetrains"][key] = _merge(dict(doc["valvetrains"][vname]), ov)
    d2["events"] = dict(get_section(doc, "events", ""))
    if vname not in d2["events"]:
        raise ConfigError(f"events.{vname}: no cam event for the valvetrain of {path}", path=f"events.{vname}")
    d2["events"][key] = _merge(dict(d2["events"][vname]), eov)
    try:
        return load_valvetrain(d2, key)
    except ConfigError as exc:
        msg = str(exc.message).replace(f"valvetrains.{key}", f"{path}.overrides (over valvetrains.{vname})")
        msg = msg.replace(f"events.{key}", f"{path}.event_overrides (over events.{vname})")
        raise ConfigError(msg, exc.hint, path=path) from None
