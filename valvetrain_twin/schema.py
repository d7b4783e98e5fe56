"""Declarative config schema: one table of field specs per YAML section (the ``ParamSpec`` pattern of
:mod:`valvetrain_twin.monitor.config`, in a shared place).

A :class:`Field` is one YAML key: its unit (the key's suffix, as written in the file), its limits,
its default (in the YAML's units), its description and its kind. A :class:`Section` is an ordered
table of fields and sub-sections. From these tables

* the loaders validate (:meth:`Section.check_keys`, :meth:`Section.read`, :meth:`Section.load`):
  every message is the one-line :func:`valvetrain_twin.config.check_number` /
  :func:`~valvetrain_twin.config.check_keys` message naming the YAML path, the value and the limit,
  with bounded reprs only (a YAML alias bomb is never expanded);
* the dataclass defaults come (:meth:`Section.si_default`);
* the ROS parameter descriptors of ``sim_node`` take their ranges (:func:`field_at` in
  ``vt_params.py``);
* the reference ``docs/config_schema.md`` is generated (:func:`markdown`; a test keeps it equal).

The tables themselves live with their loaders: :mod:`valvetrain_twin.cam.schema` (``events:``) and
:mod:`valvetrain_twin.dynamics.schema` (``valvetrains:``, ``engine:``). SI inside: a field's
``scale`` converts its YAML value to SI (``SI = value * scale``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

from .config import brepr, check_choice, check_keys, check_number
from .errors import ConfigError


class _Required:
    """Sentinel default: the key must be given (see :attr:`Field.when` for conditional ones)."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Derived:
    """A default computed from other values (``text`` says how, for docs and descriptors). ``fn`` takes
    the section's YAML values (``{key: value}``, validated, defaults filled) and returns the default in
    YAML units; ``fn`` None: the loader computes it from values outside the section and passes it."""
    text: str
    fn: Callable[[Mapping[str, Any]], Any] | None = None


@dataclass(frozen=True)
class Field:
    """One YAML key of a section.

    ``unit`` is the unit in the key's suffix as shown in messages ('' for a pure number); ``lo``/``hi``
    the static limits (``*_open``: the bound itself is refused); ``lo_key``/``hi_key`` a sibling key
    whose value (same unit) is the bound instead; ``default`` in YAML units (:data:`REQUIRED`, None =
    optional and absent means "not given", a :class:`Derived`); ``kind`` float | int | choice | law |
    text | file; ``scale`` SI = YAML value x scale; ``attr`` the dataclass attribute it fills;
    ``when`` the condition of a conditionally required key (it is then not required by check_keys);
    ``read`` False: the key is accepted but not used by the loader; ``extra`` a cross-check of the
    loader that is no range of the key itself (shown in docs and ROS descriptors).
    """
    key: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    default: Any = REQUIRED
    description: str = ""
    kind: str = "float"
    scale: float = 1.0
    attr: str = ""
    lo_key: str = ""
    hi_key: str = ""
    choices: tuple[str, ...] = ()
    when: str = ""
    read: bool = True
    extra: str = ""

    @property
    def numeric(self) -> bool:
        return self.kind in ("float", "int")

    @property
    def required(self) -> bool:
        """Required by the section's key check (a conditionally required key is not)."""
        return self.default is REQUIRED and not self.when

    def check(self, value: Any, path: str, lo: float | None = None, hi: float | None = None) -> Any:
        """``value`` (YAML units) checked against the limits (``lo``/``hi``: the resolved sibling bounds);
        returns it as float (int for ``int``, the string for ``choice``). ConfigError names ``path``."""
        if self.kind == "choice":
            return check_choice(value, path, self.choices)
        if self.kind == "text":  # a scalar as text; a structure is refused (its str() may be unbounded)
            if value is None or isinstance(value, (str, int, float, bool)):
                return str(value)
            raise ConfigError(f"{path} = {brepr(value)}: expected text, found {type(value).__name__}", path=path)
        if not self.numeric:
            return value
        v = check_number(value, path, lo=self.lo if lo is None else lo, hi=self.hi if hi is None else hi,
                         lo_open=self.lo_open, hi_open=self.hi_open, unit=self.unit, integer=self.kind == "int")
        return int(v) if self.kind == "int" else v

    def rule(self) -> str:
        """The limits in words, e.g. ``> 0 N/mm and <= 1e+07 N/mm`` (sibling bounds by name)."""
        u = f" {self.unit}" if self.unit else ""
        parts = []
        if self.lo is not None or self.lo_key:
            parts.append(f"{'>' if self.lo_open else '>='} " + (self.lo_key or f"{self.lo:g}{u}"))
        if self.hi is not None or self.hi_key:
            parts.append(f"{'<' if self.hi_open else '<='} " + (self.hi_key or f"{self.hi:g}{u}"))
        return " and ".join(parts)

    def default_text(self) -> str:
        d = self.default
        if d is REQUIRED:
            return f"required when {self.when}" if self.when else "required"
        if d is None:
            return "not given"
        if isinstance(d, Derived):
            return d.text
        if isinstance(d, float):
            return f"{d:g}"
        return str(d)


@dataclass(frozen=True)
class Section:
    """An ordered table of fields and sub-sections (a YAML mapping).

    ``key`` is the YAML key under the parent ('' at the root), ``yaml`` the dotted YAML path shown in the
    docs (``valvetrains.<valve>.camshaft``), ``many`` a section given once or as a list (springs),
    ``optional`` a sub-section that may be left out, ``open`` a section whose other keys are not checked,
    ``title`` a heading in the docs besides the path (two forms of one section).
    """
    key: str
    yaml: str
    items: tuple["Field | Section", ...]
    description: str = ""
    many: bool = False
    optional: bool = False
    open: bool = False
    title: str = ""

    # -- lookup --------------------------------------------------------------------------------------
    def keys(self) -> tuple[str, ...]:
        return tuple(it.key for it in self.items)

    def fields(self) -> tuple[Field, ...]:
        return tuple(it for it in self.items if isinstance(it, Field))

    def field(self, key: str) -> Field:
        for it in self.items:
            if isinstance(it, Field) and it.key == key:
                return it
        raise KeyError(f"{self.yaml}: no field {key!r}")

    def section(self, key: str) -> "Section":
        for it in self.items:
            if isinstance(it, Section) and it.key == key:
                return it
        raise KeyError(f"{self.yaml}: no section {key!r}")

    def get(self, key: str) -> "Field | Section | None":
        for it in self.items:
            if it.key == key:
                return it
        return None

    def required_keys(self) -> tuple[str, ...]:
        return tuple(it.key for it in self.items
                     if (isinstance(it, Field) and it.required) or (isinstance(it, Section) and not it.optional))

    def si_default(self, key: str) -> Any:
        """The default of ``key`` in SI (for the dataclasses); ValueError when it has none."""
        f = self.field(key)
        if f.default is REQUIRED or isinstance(f.default, Derived):
            raise ValueError(f"{self.yaml}.{key} has no fixed default")
        if f.default is None or not f.numeric:
            return f.default
        return int(f.default) if f.kind == "int" else f.default * f.scale

    def walk(self, prefix: str | None = None) -> Iterator[tuple[str, Field]]:
        """(dotted YAML path, field) of every field, depth first, in table order."""
        base = self.yaml if prefix is None else prefix
        for it in self.items:
            if isinstance(it, Field):
                yield f"{base}.{it.key}", it
            else:
                yield from it.walk(f"{base}.{it.key}" + (".<i>" if it.many else ""))

    # -- validation ---------------------------------------------------------------------------------
    def check_keys(self, sec: Mapping, path: str) -> None:
        """Unknown keys (did-you-mean) and missing required keys of ``sec`` at ``path`` (ConfigError)."""
        if self.open:
            if not isinstance(sec, Mapping):
                raise ConfigError(f"{path}: expected a mapping, found {type(sec).__name__} {brepr(sec)}", path=path)
            return
        check_keys(sec, self.keys(), path, required=self.required_keys())

    def read(self, sec: Mapping, key: str, path: str, *, default: Any = REQUIRED, si: bool = True) -> Any:
        """The value of field ``key`` of ``sec`` (the mapping at YAML ``path``), checked, in SI (``si``)
        or in the YAML's units. Absent: the schema's default; ``default`` (given by a loader that computes
        a :class:`Derived` default from values outside the section) is returned as it is. A required
        key that is absent raises ConfigError naming it."""
        f = self.field(key)
        full = f"{path}.{key}"
        if key not in sec:
            if default is not REQUIRED:
                return default
            d = f.default
            if isinstance(d, Derived):
                if d.fn is None:
                    raise ValueError(f"{self.yaml}.{key}: the loader must pass the derived default")
                d = d.fn(_Siblings(self, sec, path))
            if d is REQUIRED:
                raise ConfigError(f"{full}: required value is missing", path=full)
            if d is None:
                return None
            v = d
        else:
            lo = self.read(sec, f.lo_key, path, si=False) if f.lo_key else None
            hi = self.read(sec, f.hi_key, path, si=False) if f.hi_key else None
            v = f.check(sec[key], full, lo=lo, hi=hi)
        if not f.numeric:
            return v
        if f.kind == "int":
            return int(v)
        v = float(v)
        return v * f.scale if si and f.scale != 1.0 else v

    def load(self, sec: Mapping, path: str, keys: tuple[str, ...] | None = None) -> dict[str, Any]:
        """``{attr: SI value}`` of the numeric fields (``keys``, default all that the loader reads), in
        table order; ``check_keys`` first."""
        self.check_keys(sec, path)
        out = {}
        for f in self.fields():
            if (keys is None and f.numeric and f.read) or (keys is not None and f.key in keys):
                out[f.attr or f.key] = self.read(sec, f.key, path)
        return out


class _Siblings(Mapping):
    """The YAML values of a section (validated, defaults filled) for a :class:`Derived` default."""

    def __init__(self, section: Section, sec: Mapping, path: str):
        self._s, self._sec, self._path = section, sec, path

    def __getitem__(self, key):
        return self._s.read(self._sec, key, self._path, si=False)

    def __iter__(self):
        return iter(self._s.keys())

    def __len__(self):
        return len(self._s.items)


def field_at(section: Section, parts: list[str]) -> Field | None:
    """The field at the YAML path ``parts`` below ``section`` (list indices of ``many`` sections
    skipped), or None when the schema has no such key."""
    node: Field | Section | None = section
    i = 0
    while i < len(parts):
        if not isinstance(node, Section):
            return None
        node = node.get(parts[i])
        i += 1
        if isinstance(node, Section) and node.many and i < len(parts) and parts[i].isdigit():
            i += 1
    return node if isinstance(node, Field) else None


def markdown(sections: tuple[Section, ...], title: str = "", intro: str = "") -> str:
    """A reference table per section: key, unit, limits, default, description (docs/config_schema.md)."""
    out = []
    if title:
        out += [f"# {title}", ""]
    if intro:
        out += [intro.strip(), ""]

    def emit(s: Section, yaml: str):
        rows = [f for f in s.fields()]
        if rows:
            out.append(f"## `{yaml}`" + (f": {s.title}" if s.title else "")
                       + (" (one mapping, or a list of them)" if s.many else ""))
            out.append("")
            if s.description:
                out.extend([s.description, ""])
            out.extend(["| key | unit | limits | default | description |", "|---|---|---|---|---|"])
            for f in rows:
                limits = (f.rule() or "any finite number") if f.numeric else (" \\| ".join(f.choices) or f.kind)
                if not f.read:
                    limits = "not checked"
                desc = f.description + (f"; {f.extra}" if f.extra else "") + ("" if f.read else " (accepted, not read)")
                out.append(f"| `{f.key}` | {f.unit or '-'} | {limits} | "
                           f"{f.default_text()} | {desc} |")
            out.append("")
        for it in s.items:
            if isinstance(it, Section):
                emit(it, f"{yaml}.{it.key}" + ("[i]" if it.many else ""))

    for s in sections:
        emit(s, s.yaml)
    return "\n".join(out).rstrip() + "\n"


@dataclass(frozen=True)
class NodeParam:
    """One ROS parameter of a node, declared from this table (its one source): ``default`` (its type is
    the parameter's: write doubles as floats), ``lo``/``hi`` the inclusive range of a number,
    ``array_type`` ('double' | 'string' | 'integer') of a list, ``constraints`` in words. The node's
    params file in ``config/`` lists the same defaults; a test keeps them equal."""
    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    array_type: str | None = None
    constraints: str = ""


def node_defaults(params: Mapping[str, NodeParam]) -> dict[str, Any]:
    """{name: default} of a node's parameter table (lists copied)."""
    return {k: (list(p.default) if isinstance(p.default, (list, tuple)) else p.default) for k, p in params.items()}
