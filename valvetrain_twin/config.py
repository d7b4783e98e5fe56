"""YAML configuration: loading, ``--set key=value`` overrides, and value checks.

All config readers (cam events, valvetrain parameters, node parameter files) go through these
functions so that every fault is reported the same way: a :class:`~valvetrain_twin.errors.ConfigError`
naming the file, the dotted YAML path, the value found and the allowed range.
"""

from __future__ import annotations

import difflib
import math
import os
import reprlib
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

from .errors import ConfigError, InputError

#: the package's own config folder (source tree or installed share/ via ament layout)
PACKAGE_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


def default_config_path(name: str = "dmu_engine.yaml") -> Path:
    """Path of a config file shipped with the package (source tree, or ``share/valvetrain_twin/config``)."""
    candidates = [PACKAGE_CONFIG_DIR / name]
    try:  # installed ROS layout
        from ament_index_python.packages import get_package_share_directory  # type: ignore

        candidates.append(Path(get_package_share_directory("valvetrain_twin")) / "config" / name)
    except Exception:  # noqa: BLE001 - ament index absent or package not indexed
        pass

    candidates.append(Path(sys.prefix) / "share" / "valvetrain_twin" / "config" / name)
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError(f"shipped config file {name!r} not found (looked in {', '.join(map(str, candidates))})",
                      "pass --config FILE explicitly")


#: most ``key.path=value`` overrides a config takes, and the longest one [characters]: 20,000 items
#: held a node's executor for 10.7 s (issue 11 §7); the shipped tools use a handful
MAX_OVERRIDES = 1000
MAX_OVERRIDE_CHARS = 4096


def config_roots(extra: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """Folders a node may read a config file from at runtime (a parameter change, a ``derived``
    message): the shipped config folder, the working directory (unless it is ``/``: a service
    started there would open the whole file system), and ``extra`` (resolved)."""
    cwd = Path.cwd()
    roots = [PACKAGE_CONFIG_DIR] + ([cwd] if Path(os.path.realpath(cwd)) != Path("/") else [])
    try:
        roots.append(default_config_path().parent)
    except ConfigError:
        pass
    roots.extend(Path(r) for r in extra if str(r).strip())
    out: list[Path] = []
    for r in roots:
        r = Path(os.path.realpath(r))
        if r not in out:
            out.append(r)
    return out


def check_config_path(path: str | os.PathLike, roots: Iterable[Path], what: str = "config_file") -> Path:
    """``path`` resolved (symlinks followed), or ConfigError when it lies under none of ``roots``."""
    real = Path(os.path.realpath(os.fspath(path)))
    roots = list(roots)
    if not any(real == r or r in real.parents for r in roots):
        raise ConfigError(f"{what} {brepr(str(path))} is outside the folders this node reads configs from "
                          f"({', '.join(map(str, roots))})",
                          "put the file there, or add its folder to the node's allowed_config_roots parameter")
    return real


#: largest config file read [bytes]: the shipped engine file is 15 kB; PyYAML parsed a 4 MiB one in 20 s on a
#: busy 2-core machine, holding a node's executor all along (1 MiB: 4.3 s there)
MAX_YAML_BYTES = 2 ** 20
#: longest repr of a user value in an error message [characters]
MAX_REPR = 120

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxtuple = 3, 6, 6, 6
_REPR.maxstring = _REPR.maxother = 60


def brepr(value: Any) -> str:
    """Bounded repr of a user value for an error message: nesting, items and length cut (``...``), so a
    value built of shared references (a YAML alias bomb) never expands without bound."""
    r = _REPR.repr(value)
    return r if len(r) <= MAX_REPR else r[:MAX_REPR - 3] + "..."


class _NoAliasLoader(yaml.SafeLoader):
    """safe_load without anchors and aliases: a few hundred bytes of nested aliases (a "billion laughs"
    document) would expand into a structure that every later walk or repr of it cannot finish.
    The twin's configs do not need them."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            raise ConfigError(f"YAML alias *{str(ev.anchor)[:40]} at line {ev.start_mark.line + 1}: aliases are not "
                              "accepted in the twin's YAML", "write the value out instead of &anchor / *alias")
        return super().compose_node(parent, index)


def safe_yaml(text: str) -> Any:
    """``yaml.safe_load`` that refuses aliases (see :class:`_NoAliasLoader`); ConfigError names the alias."""
    loader = _NoAliasLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def load_yaml(path: str | os.PathLike) -> dict:
    """Read a YAML mapping from ``path``; a missing file or malformed YAML raises ConfigError."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file {str(p)!r} does not exist", "check the path or use one from config/")
    if not p.is_file():
        raise ConfigError(f"config path {str(p)!r} is not a file")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(p)!r}: {exc.strerror}") from None
    if size > MAX_YAML_BYTES:
        raise ConfigError(f"config file {str(p)!r} is {size / 2 ** 20:.1f} MiB: larger than the "
                          f"{MAX_YAML_BYTES / 2 ** 20:.0f} MiB a twin config may be", "give the valvetrain YAML itself")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {str(p)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r} is not UTF-8 text (byte {exc.start})",
                          "give a YAML text file") from None
    try:
        data = safe_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"malformed YAML in {str(p)!r}{where}: {problem}", "fix the YAML syntax") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r} must hold a mapping at top level, found {type(data).__name__}")
    return data


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse one ``--set`` item ``a.b.c=value``; the value is parsed as YAML (``1.5``, ``true``, ``[1, 2]``)."""
    if "=" not in item:
        raise ConfigError(f"--set {brepr(item)}: expected key=value", "e.g. --set valvetrains.exhaust.valve.mass_kg=0.25")
    key, _, raw = item.partition("=")
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {brepr(item)}: empty key or key part")
    try:
        value = safe_yaml(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return key.split("."), value


def apply_overrides(data: dict, overrides: Iterable[str] | None) -> dict:
    """Return a copy of ``data`` with each ``key.path=value`` override applied.

    An override must name an existing key (with a did-you-mean when it does not), except that new
    keys may be added under an existing mapping when ``+`` prefixes the key (``+a.b.new=1``).
    """
    import copy

    overrides = list(overrides or ())
    if len(overrides) > MAX_OVERRIDES:
        raise ConfigError(f"{len(overrides):,} overrides: more than the {MAX_OVERRIDES:,} a config may take",
                          "put the values into a YAML file and name that file instead")
    for item in overrides:
        if not isinstance(item, str) or len(item) > MAX_OVERRIDE_CHARS:
            raise ConfigError(f"override {brepr(item)}: not a string of at most {MAX_OVERRIDE_CHARS} characters",
                              "write key.path=value")
    out = copy.deepcopy(data)
    for item in overrides:
        allow_new = item.startswith("+")
        parts, value = parse_override(item[1:] if allow_new else item)
        node: Any = out
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            here = ".".join(parts[: i + 1])
            if isinstance(node, list):
                try:
                    idx = int(part)
                    node[idx]  # noqa: B018 - bounds check
                except (ValueError, IndexError):
                    raise ConfigError(f"--set {'.'.join(parts)}: {brepr(here)} is not a valid list index",
                                      path=here) from None
                if last:
                    node[idx] = value
                else:
                    node = node[idx]
                continue
            if not isinstance(node, dict):
                raise ConfigError(f"--set {'.'.join(parts)}: {'.'.join(parts[:i])!r} is a value, not a section",
                                  path=here)
            if part not in node and not allow_new:
                raise ConfigError(f"--set {'.'.join(parts)}: unknown key {brepr(here)}{did_you_mean(part, node.keys())}",
                                  path=here)
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
    return out


def load_config(path: str | os.PathLike | None, overrides: Iterable[str] | None = None,
                default: str = "dmu_engine.yaml") -> tuple[dict, Path]:
    """Load a config file (or the shipped default) and apply ``--set`` overrides. Returns (data, path)."""
    p = Path(path) if path else default_config_path(default)
    return apply_overrides(load_yaml(p), overrides), p


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or ``''``."""
    match = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {match[0]!r}?)" if match else ""


def check_keys(section: Mapping, allowed: Iterable[str], path: str, required: Iterable[str] = ()) -> None:
    """Reject unknown keys (with did-you-mean) and missing required keys of a mapping at ``path``."""
    if not isinstance(section, Mapping):
        raise ConfigError(f"{path}: expected a mapping, found {type(section).__name__} {brepr(section)}", path=path)
    allowed = list(allowed)
    for key in section:
        if key not in allowed:
            raise ConfigError(f"{path}.{key}: unknown key{did_you_mean(key, allowed)}",
                              f"allowed keys: {', '.join(allowed)}", path=f"{path}.{key}")
    for key in required:
        if key not in section:
            raise ConfigError(f"{path}.{key}: required key is missing", path=f"{path}.{key}")


def get_section(data: Mapping, key: str, path: str, required: bool = True) -> dict:
    """The mapping ``data[key]`` (``{}`` when optional and absent)."""
    if key not in data:
        if required:
            raise ConfigError(f"{path}.{key}: required section is missing" if path else f"{key}: required section is missing",
                              path=f"{path}.{key}" if path else key)
        return {}
    value = data[key]
    full = f"{path}.{key}" if path else key
    if not isinstance(value, Mapping):
        raise ConfigError(f"{full}: expected a mapping, found {type(value).__name__} {brepr(value)}", path=full)
    return dict(value)


def get_named_section(data: Mapping, section: str, name: str, path: str = "", what: str = "entry",
                      hint: str | None = None) -> dict:
    """The mapping ``data[section][name]``, e.g. ``get_named_section(cfg, "events", "intake", what="valve event")``.

    ``path`` is the dotted YAML path of ``data`` ('' at top level). A missing ``section`` is the
    :func:`get_section` error; a missing ``name`` raises ConfigError
    ``events.intak: no such valve event (did you mean 'intake'?) (defined: intake, exhaust)``
    (``hint`` is added to the list of defined names).
    """
    sec = get_section(data, section, path)
    full = f"{path}.{section}" if path else section
    if name not in sec:
        defined = f"defined: {', '.join(map(str, sec)) or 'none'}"
        raise ConfigError(f"{full}.{name}: no such {what}{did_you_mean(name, sec.keys())}",
                          f"{defined}; {hint}" if hint else defined, path=f"{full}.{name}")
    return get_section(sec, name, full)


def check_number(value: Any, path: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False, unit: str = "", integer: bool = False) -> float:
    """Check that ``value`` is a finite number within [lo, hi] (open ends when ``*_open``); return it as float.

    ``unit`` is shown in the message, e.g. ``check_number(m, "valve.mass_kg", lo=0, lo_open=True, unit="kg")``
    fails with ``valve.mass_kg = -0.1 kg is out of range: must be > 0 kg``.
    """
    u = f" {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{path} = {brepr(value)}: expected a number{' [' + unit + ']' if unit else ''}, "
                          f"found {type(value).__name__}", path=path)
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{path} = {brepr(value)}{u}: must be a finite number (NaN/inf given)", path=path)
    if integer and (not v.is_integer()):
        raise ConfigError(f"{path} = {brepr(value)}: expected a whole number", path=path)
    bad = (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and (v >= hi if hi_open else v > hi))
    if bad:
        parts = []
        if lo is not None:
            parts.append(f"{'>' if lo_open else '>='} {lo:g}{u}")
        if hi is not None:
            parts.append(f"{'<' if hi_open else '<='} {hi:g}{u}")
        raise ConfigError(f"{path} = {v:g}{u} is out of range: must be {' and '.join(parts)}", path=path)
    return v


#: physical bound of any engine speed the twin accepts [rpm]: engines with valve springs (even racing
#: engines) run below 20 000 rpm, so a larger number is a typo or a unit mix-up
MAX_ENGINE_RPM = 20000.0
#: the slowest engine speed a command takes [rpm]: a cranking starter turns an engine at ~100 rpm;
#: below 1 rpm (2.5e-300 was accepted) the valve dynamics are quasi-static and the number is a typo
MIN_ENGINE_RPM = 1.0


def check_engine_rpm(value: Any, name: str, overspeed_rpm: float | None = None) -> float:
    """An engine speed [rpm] given on the command line: finite, at least :data:`MIN_ENGINE_RPM` and at
    most 2 x the engine's overspeed (``engine.overspeed_rpm``) when it is known, else at most
    :data:`MAX_ENGINE_RPM`. Raises InputError naming the option, the value and the limit with its reason."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} {brepr(value)}: the engine speed must be a finite number > 0 rpm")
    v = float(value)
    if v < MIN_ENGINE_RPM:
        raise InputError(f"{name} {v:g} rpm is below {MIN_ENGINE_RPM:g} rpm, the slowest speed the twin takes",
                         "give the engine (crank) speed in rpm")
    if overspeed_rpm and 2.0 * overspeed_rpm < MAX_ENGINE_RPM:
        hi, why = 2.0 * overspeed_rpm, f"2 x the engine's overspeed {overspeed_rpm:g} rpm (engine.overspeed_rpm)"
    else:
        hi, why = MAX_ENGINE_RPM, "the physical bound of engines with valve springs"
    if v > hi:
        raise InputError(f"{name} {v:g} rpm is above the limit {hi:g} rpm = {why}",
                         "give the engine (crank) speed in rpm")
    return v


def check_choice(value: Any, path: str, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices`` (with did-you-mean)."""
    choices = list(choices)
    if not isinstance(value, str) or value not in choices:
        # did-you-mean only for a string: str() of a non-string (a structure of shared references, what a
        # YAML alias bomb expands to) would expand it without bound
        near = did_you_mean(value[:MAX_REPR], choices) if isinstance(value, str) else ""
        raise ConfigError(f"{path} = {brepr(value)}: unknown value{near}",
                          f"choose one of: {', '.join(choices)}", path=path)
    return value
