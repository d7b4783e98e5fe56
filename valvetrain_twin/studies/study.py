"""Study files (``config/studies/*.yaml``): parsing and validation into a :class:`Study`.

A study names a base config and valve, the model and speeds, the **factors** (any value ``--set``
accepts, by its dotted YAML path) and a **design** (full factorial, Latin hypercube, Sobol, or a
Monte Carlo of tolerances around the nominal). The format is documented in docs/studies.md.
Every fault is a :class:`~valvetrain_twin.errors.ConfigError` of one line naming the study file,
the YAML path in it and what to do.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..config import (apply_overrides, brepr, check_choice, check_engine_rpm, check_keys, check_number,
                      default_config_path, load_yaml)
from ..errors import ConfigError, TwinError
from ..units import unit_of

DESIGN_TYPES = ("full-factorial", "latin-hypercube", "sobol", "monte-carlo")
DISTRIBUTIONS = ("normal", "uniform")
#: most designs a study may ask for (a typo in ``samples`` or a 10-factor factorial stops here)
MAX_DESIGNS = 100_000
#: most speeds per design
MAX_SPEEDS = 2000

_STUDY_KEYS = ("study", "description", "config", "valve", "model", "speeds", "spacing_deg",
               "separation_resolution_rpm", "batch_size", "design", "optimize", "factors")
_FACTOR_KEYS = ("path", "levels", "range", "n_levels", "integer", "tolerance", "distribution", "nominal", "unit")
_DESIGN_KEYS = ("type", "samples", "seed", "include_base")


@dataclass
class Factor:
    """One study factor: a config value addressed by ``path`` (as ``--set path=value``).

    Exactly one of: ``levels`` (numbers or strings, e.g. law names), ``range`` [lo, hi] (continuous;
    ``n_levels`` evenly spaced values for a full factorial), ``tolerance`` (Monte Carlo: ``plus_minus``
    in the factor's unit or ``percent`` of the nominal; ``distribution`` normal with the tolerance as
    ±3σ, or uniform over ±tolerance). ``nominal`` defaults to the base config's value.
    """
    name: str
    path: str
    unit: str = ""
    levels: list | None = None
    range: tuple[float, float] | None = None
    n_levels: int | None = None
    integer: bool = False
    tolerance: dict | None = None
    distribution: str = "normal"
    nominal: Any = None

    @property
    def categorical(self) -> bool:
        return self.levels is not None and any(isinstance(v, str) for v in self.levels)


@dataclass
class Study:
    """A parsed, validated study. ``base_config`` is the base config mapping (no overrides applied)."""
    name: str
    path: Path | None
    config_path: Path
    base_config: dict
    valve: str
    model: str
    speeds_rpm: list[float]
    spacing_deg: float
    separation_resolution_rpm: float | None
    batch_size: int | None     # designs per task; None: auto (runner.auto_batch_size)
    design_type: str
    samples: int | None
    seed: int
    include_base: bool
    factors: list[Factor]
    raw: dict = field(default_factory=dict)
    description: str = ""
    optimize: Any = None       # valvetrain_twin.studies.optimize.OptimizeSpec when the study has ``optimize:``

    @property
    def rated_rpm(self) -> float | None:
        return _opt_float(self.base_config.get("engine", {}).get("rated_speed_rpm"))

    @property
    def overspeed_rpm(self) -> float | None:
        return _opt_float(self.base_config.get("engine", {}).get("overspeed_rpm"))

    def eval_speeds(self) -> list[float]:
        """The speeds every design runs [rpm]: the study's speeds plus rated and overspeed (sorted, unique)."""
        s = set(self.speeds_rpm)
        for extra in (self.rated_rpm, self.overspeed_rpm):
            if extra is not None:
                s.add(float(extra))
        return sorted(s)

    def fingerprint(self) -> str:
        """sha256 of what decides the results (study mapping + base config): ``--resume`` checks it."""
        blob = json.dumps({"study": self.raw, "config": self.base_config}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def job(self) -> dict:
        """What a worker needs to evaluate designs (plain, picklable, no file access)."""
        return {"base_config": self.base_config, "valve": self.valve, "model": self.model,
                "speeds_rpm": self.eval_speeds(), "grid_rpm": list(self.speeds_rpm), "spacing_deg": self.spacing_deg,
                "separation_resolution_rpm": self.separation_resolution_rpm,
                "rated_rpm": self.rated_rpm, "overspeed_rpm": self.overspeed_rpm}


def _opt_float(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def config_value(cfg: Mapping, path: str) -> Any:
    """Value at dotted ``path`` of a config mapping (list items by index); KeyError when absent."""
    node: Any = cfg
    for part in path.split("."):
        if isinstance(node, list):
            node = node[int(part)]
        elif isinstance(node, Mapping):
            node = node[part]
        else:
            raise KeyError(path)
    return node


def override_item(path: str, value: Any) -> str:
    """The ``--set`` item ``path=value`` (the value as JSON, which is YAML)."""
    if isinstance(value, float) and value.is_integer():
        value = float(value)
    return f"{path}={json.dumps(value)}"


def load_study(path: str | Path) -> Study:
    """Read and check a study file; relative ``config:`` paths are relative to the study file."""
    p = Path(path)
    data = load_yaml(p)
    return parse_study(data, p)


def parse_study(data: Mapping, path: Path | None = None) -> Study:
    """Check a study mapping (see docs/studies.md) and return the :class:`Study`."""
    where = f"study {str(path)!r}" if path else "study"

    def err(msg: str, hint: str | None = None, key: str | None = None) -> ConfigError:
        return ConfigError(f"{where}: {msg}", hint, path=key)

    try:
        check_keys(data, _STUDY_KEYS, "study", required=("factors", "speeds"))
    except ConfigError as exc:
        raise err(str(exc), key=exc.path) from None
    if "design" not in data and "optimize" not in data:
        raise err("study.design: required section is missing", "give design: (explore) and/or optimize: (optimize)",
                  key="design")
    name = str(data.get("study") or (path.stem if path else "study"))
    # base config
    cfg_ref = data.get("config")
    if cfg_ref is None:
        cfg_path = default_config_path()
    else:
        if not isinstance(cfg_ref, str) or not cfg_ref.strip():
            raise err(f"config = {brepr(cfg_ref)}: expected a file path", key="config")
        cfg_path = Path(cfg_ref)
        if not cfg_path.is_absolute() and path is not None:
            cfg_path = path.parent / cfg_path
    try:
        base = load_yaml(cfg_path)
    except ConfigError as exc:
        raise err(f"config: {exc}", key="config") from None
    from ..dynamics import load_valvetrain
    from ..dynamics.models import model_names

    try:
        valve = _pick_valve(base, data.get("valve"))
        model = check_choice(data.get("model", "1dof"), "model", model_names())
        vt = load_valvetrain(base, valve)
    except TwinError as exc:
        raise err(str(exc), "the base design must load: fix the base config or the study's valve/model") from None
    if model != "1dof" and vt.is_reduced:
        raise err(f"model {model}: the valvetrain {valve!r} is a reduced one (only 1dof runs)", key="model")
    speeds = _speeds(data.get("speeds"), err, base)
    try:
        spacing = check_number(data.get("spacing_deg", 0.5), "spacing_deg", lo=0.01, hi=5.0, unit="cam deg")
        res = data.get("separation_resolution_rpm", None)
        res = None if res is None else check_number(res, "separation_resolution_rpm", lo=0.1, hi=1000.0, unit="rpm")
        batch = data.get("batch_size", "auto")
        if isinstance(batch, str) and batch != "auto":
            raise ConfigError(f"batch_size = {brepr(batch)}: expected a number of designs per Dask task or auto",
                              "leave it out (auto: sized from the model's cost a design)", path="batch_size")
        # None: auto, sized per run from the model's cost a design and the workers (runner.auto_batch_size)
        batch = None if batch == "auto" else int(check_number(batch, "batch_size", lo=1, hi=10000, integer=True))
    except ConfigError as exc:
        raise err(str(exc), key=exc.path) from None
    # design
    des = data.get("design", {"type": "optimize"})
    try:
        check_keys(des, _DESIGN_KEYS, "design", required=("type",))
        dtype = des["type"] if "design" not in data else check_choice(des["type"], "design.type", DESIGN_TYPES)
        samples = des.get("samples")
        if dtype == "optimize":
            pass
        elif dtype != "full-factorial":
            if samples is None:
                raise ConfigError(f"design.samples: required for a {dtype} design", path="design.samples")
            samples = int(check_number(samples, "design.samples", lo=1, hi=MAX_DESIGNS, integer=True))
            if dtype == "sobol" and samples & (samples - 1):
                raise ConfigError(f"design.samples = {samples}: a Sobol design needs a power of 2 (its balance "
                                  "properties hold only there)", f"use {1 << (samples - 1).bit_length()} or "
                                  f"{1 << (samples.bit_length() - 1)}", path="design.samples")
        elif samples is not None:
            raise ConfigError("design.samples: a full-factorial design has no samples (its size is the product "
                              "of the factors' levels)", "drop samples", path="design.samples")
        seed = int(check_number(des.get("seed", 0), "design.seed", lo=0, hi=2 ** 32 - 1, integer=True))
        inc = des.get("include_base", True)
        if not isinstance(inc, bool):
            raise ConfigError(f"design.include_base = {brepr(inc)}: expected true or false", path="design.include_base")
    except ConfigError as exc:
        raise err(str(exc), key=exc.path) from None
    factors = _factors(data["factors"], dtype, base, err)
    opt = None
    if "optimize" in data:
        from .optimize import parse_optimize

        opt = parse_optimize(data["optimize"], where)
        for f in factors:
            if f.tolerance is not None:
                raise err(f"factors.{f.name}.tolerance: optimize needs levels or a range", key=f"factors.{f.name}")
    st = Study(name=name, path=path, config_path=cfg_path, base_config=base, valve=valve, model=model,
               speeds_rpm=speeds, spacing_deg=spacing, separation_resolution_rpm=res, batch_size=batch,
               design_type=dtype, samples=samples, seed=seed, include_base=inc, factors=factors,
               raw=json.loads(json.dumps(dict(data), default=str)), description=str(data.get("description", "")),
               optimize=opt)
    from .designs import design_count

    n = design_count(st)
    if n > MAX_DESIGNS:
        raise err(f"{n:,} designs: more than the {MAX_DESIGNS:,} a study may have",
                  "use fewer levels or a Latin hypercube / Sobol design")
    return st


def _pick_valve(cfg: Mapping, requested) -> str:
    """``valve`` of the study, else the config's only valvetrain, else ``exhaust`` (as ``--valve``)."""
    from ..config import get_named_section

    sec = cfg.get("valvetrains")
    if requested is not None and not isinstance(requested, str):
        raise ConfigError(f"valve = {brepr(requested)}: expected a valvetrain name", path="valve")
    if requested is None:
        requested = str(next(iter(sec))) if isinstance(sec, Mapping) and len(sec) == 1 else "exhaust"
    get_named_section(cfg, "valvetrains", requested, what="valvetrain", hint="name one with valve: NAME")
    return requested


def _speeds(sp, err, base) -> list[float]:
    if isinstance(sp, Mapping):
        try:
            check_keys(sp, ("from_rpm", "to_rpm", "step_rpm"), "speeds", required=("from_rpm", "to_rpm", "step_rpm"))
            a = check_number(sp["from_rpm"], "speeds.from_rpm", lo=0, lo_open=True, unit="rpm")
            b = check_number(sp["to_rpm"], "speeds.to_rpm", lo=a, unit="rpm")
            s = check_number(sp["step_rpm"], "speeds.step_rpm", lo=0, lo_open=True, unit="rpm")
        except ConfigError as exc:
            raise err(str(exc), key=exc.path) from None
        n = int(math.floor((b - a) / s + 1e-9)) + 1
        if n > MAX_SPEEDS:
            raise err(f"speeds: {n} speeds, more than {MAX_SPEEDS}", "use a larger step_rpm", key="speeds")
        out = [a + s * i for i in range(n)]
    elif isinstance(sp, list) and sp:
        try:
            out = sorted({check_number(v, f"speeds[{i}]", lo=0, lo_open=True, unit="rpm") for i, v in enumerate(sp)})
        except ConfigError as exc:
            raise err(str(exc), key=exc.path) from None
        if len(out) > MAX_SPEEDS:
            raise err(f"speeds: {len(out)} speeds, more than {MAX_SPEEDS}", key="speeds")
    else:
        raise err(f"speeds = {brepr(sp)}: expected {{from_rpm, to_rpm, step_rpm}} or a list of engine speeds [rpm]",
                  key="speeds")
    over = _opt_float(base.get("engine", {}).get("overspeed_rpm")) if isinstance(base.get("engine"), Mapping) else None
    try:
        check_engine_rpm(out[0], "speeds (lowest)", over)
        check_engine_rpm(out[-1], "speeds (highest)", over)
    except TwinError as exc:
        raise err(str(exc), key="speeds") from None
    return out


_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _factors(fs, dtype: str, base: dict, err) -> list[Factor]:
    from .evaluate import RESPONSE_NAMES, RESERVED_NAMES

    if not isinstance(fs, Mapping) or not fs:
        raise err(f"factors = {brepr(fs)}: expected a mapping NAME: {{path: ..., levels|range|tolerance: ...}}",
                  key="factors")
    out: list[Factor] = []
    seen_paths: dict[str, str] = {}
    for name, spec in fs.items():
        key = f"factors.{name}"
        if not isinstance(name, str) or not _NAME.match(name) or name in RESPONSE_NAMES or name in RESERVED_NAMES:
            raise err(f"{key}: factor names must be identifiers (letters, digits, _) and not a response name",
                      "rename the factor", key=key)
        try:
            check_keys(spec, _FACTOR_KEYS, key, required=("path",))
        except ConfigError as exc:
            raise err(str(exc), key=exc.path) from None
        path = spec["path"]
        if not isinstance(path, str) or not path.strip():
            raise err(f"{key}.path = {brepr(path)}: expected a dotted config path such as "
                      "valvetrains.exhaust.springs.0.rate_n_per_mm", key=f"{key}.path")
        path = path.strip()
        if path in seen_paths:
            raise err(f"{key}.path {path!r}: already the path of factor {seen_paths[path]!r}", key=f"{key}.path")
        seen_paths[path] = name
        try:
            current = config_value(base, path)
        except (KeyError, IndexError, ValueError):
            current = None
            try:  # the loader's own message, with its did-you-mean
                apply_overrides(base, [override_item(path, 0)])
            except ConfigError as exc:
                raise err(f"{key}.path: {exc}", "name an existing key of the base config", key=f"{key}.path") from None
        if isinstance(current, (Mapping, list)):
            raise err(f"{key}.path {path!r} is a section of the config, not a value", key=f"{key}.path")
        kinds = [k for k in ("levels", "range", "tolerance") if k in spec]
        if len(kinds) != 1:
            raise err(f"{key}: give exactly one of levels, range, tolerance (found {', '.join(kinds) or 'none'})",
                      key=key)
        kind = kinds[0]
        f = Factor(name=name, path=path, unit=str(spec.get("unit", unit_of(path))),
                   integer=bool(spec.get("integer", False)))
        if kind == "tolerance" and dtype != "monte-carlo":
            raise err(f"{key}.tolerance: only a monte-carlo design draws tolerances", "use levels or range", key=key)
        if kind != "tolerance" and dtype == "monte-carlo":
            raise err(f"{key}.{kind}: a monte-carlo design draws every factor from its tolerance",
                      "give tolerance: {plus_minus: X} or {percent: P}", key=key)
        try:
            if kind == "levels":
                lv = spec["levels"]
                if not isinstance(lv, list) or not lv:
                    raise ConfigError(f"{key}.levels = {brepr(lv)}: expected a non-empty list", path=f"{key}.levels")
                for i, v in enumerate(lv):
                    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
                        raise ConfigError(f"{key}.levels[{i}] = {brepr(v)}: expected a number or a name",
                                          path=f"{key}.levels")
                    if isinstance(v, float) and not math.isfinite(v):
                        raise ConfigError(f"{key}.levels[{i}] = {v}: must be finite", path=f"{key}.levels")
                if len(set(map(repr, lv))) != len(lv):
                    raise ConfigError(f"{key}.levels: a level is repeated", path=f"{key}.levels")
                if any(isinstance(v, str) for v in lv) and not all(isinstance(v, str) for v in lv):
                    raise ConfigError(f"{key}.levels: mixes names and numbers", path=f"{key}.levels")
                f.levels = list(lv)
            elif kind == "range":
                r = spec["range"]
                if not (isinstance(r, list) and len(r) == 2):
                    raise ConfigError(f"{key}.range = {brepr(r)}: expected [low, high]", path=f"{key}.range")
                lo = check_number(r[0], f"{key}.range[0]", unit=f.unit)
                hi = check_number(r[1], f"{key}.range[1]", lo=lo, lo_open=True, unit=f.unit)
                f.range = (lo, hi)
                if dtype == "full-factorial":
                    if "n_levels" not in spec:
                        raise ConfigError(f"{key}: a range in a full-factorial design needs n_levels",
                                          "e.g. n_levels: 3, or give levels", path=f"{key}.n_levels")
                    f.n_levels = int(check_number(spec["n_levels"], f"{key}.n_levels", lo=2, hi=1000, integer=True))
            else:
                tol = spec["tolerance"]
                if not isinstance(tol, Mapping) or len(tol) != 1 or next(iter(tol)) not in ("plus_minus", "percent"):
                    unit = f.unit or "the unit of the value"
                    raise ConfigError(f"{key}.tolerance = {brepr(tol)}: expected {{plus_minus: X}} (in {unit}) or "
                                      "{percent: P}", path=f"{key}.tolerance")
                (tk, tv), = tol.items()
                check_number(tv, f"{key}.tolerance.{tk}", lo=0, lo_open=True, unit=f.unit if tk == "plus_minus" else "%")
                f.tolerance = {tk: float(tv)}
                f.distribution = check_choice(spec.get("distribution", "normal"), f"{key}.distribution", DISTRIBUTIONS)
                nom = spec.get("nominal", current)
                f.nominal = check_number(nom, f"{key}.nominal" if "nominal" in spec else f"{key} (nominal: the config's "
                                         f"{path})", unit=f.unit)
            if "n_levels" in spec and f.n_levels is None:
                raise ConfigError(f"{key}.n_levels: only for a range in a full-factorial design", path=f"{key}.n_levels")
            if "nominal" in spec and kind != "tolerance":
                raise ConfigError(f"{key}.nominal: only for a tolerance (the base design is the config's value)",
                                  path=f"{key}.nominal")
        except ConfigError as exc:
            raise err(str(exc), key=exc.path) from None
        # the path takes a value of the factor's kind (the loader's check of the key)
        probe = f.levels[0] if f.levels else (f.range[0] if f.range else f.nominal)
        try:
            apply_overrides(base, [override_item(path, probe)])
        except ConfigError as exc:
            raise err(f"{key}.path: {exc}", key=f"{key}.path") from None
        out.append(f)
    return out
