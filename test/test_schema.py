"""The declarative config schema (valvetrain_twin/schema.py, cam/schema.py, dynamics/schema.py) is the one
source of the loaders' checks, the dataclass defaults, sim_node's ROS descriptors and the docs table."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

from valvetrain_twin.cam import schema as cam_schema
from valvetrain_twin.cam.event import ValveEvent, load_event
from valvetrain_twin.config import default_config_path, load_yaml
from valvetrain_twin.dynamics import load_valvetrain
from valvetrain_twin.dynamics import schema as dyn_schema
from valvetrain_twin.dynamics.params import Gas, Reduced, Valvetrain
from valvetrain_twin.errors import ConfigError
from valvetrain_twin.schema import REQUIRED, Derived, Field, Section, field_at

REPO = Path(__file__).resolve().parent.parent
SHIPPED = ("dmu_engine.yaml", "paper_fig2b.yaml", "qsk19_pushrod.yaml")
ROOTS = (dyn_schema.ENGINE, *cam_schema.SECTIONS, *dyn_schema.SECTIONS)


def _all_fields():
    seen = {}
    for root in ROOTS:
        for path, f in root.walk():
            seen[path] = (root, f)
    return seen


def _leaves(node, path):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, f"{path}.{i}")
    else:
        yield path, node


def _set(cfg, path, value):
    c = copy.deepcopy(cfg)
    node = c
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    node[int(parts[-1]) if isinstance(node, list) else parts[-1]] = value
    return c


def _form(cfg, section, valve):
    sec = cfg[section][valve]
    if section == "events":
        return cam_schema.TABLE_EVENT if "lift_table" in sec else cam_schema.EVENT
    return dyn_schema.REDUCED_VALVETRAIN if "reduced" in sec else dyn_schema.VALVETRAIN


def _shipped_leaves():
    """(file, cfg, valve, YAML path, value, field) of every leaf of the shipped valvetrain YAMLs."""
    out = []
    for name in SHIPPED:
        cfg = load_yaml(default_config_path(name))
        for valve in cfg["valvetrains"]:
            for section in ("events", "valvetrains"):
                form = _form(cfg, section, valve)
                for path, v in _leaves(cfg[section][valve], f"{section}.{valve}"):
                    out.append((name, cfg, valve, path, v, field_at(form, path.split(".")[2:])))
    return out


LEAVES = _shipped_leaves()


# ------------------------------------------------------------------------------------ the tables
def test_every_default_passes_its_own_limits():
    n = 0
    for path, (_, f) in _all_fields().items():
        d = f.default
        if d is REQUIRED or d is None or isinstance(d, Derived) or not f.numeric:
            if f.kind == "choice" and isinstance(d, str):
                assert d in f.choices, path
            continue
        f.check(d, path)                  # raises ConfigError when the default is outside its limits
        if f.kind == "int":
            assert float(d).is_integer(), path
        n += 1
    assert n >= 25
    # derived defaults pass too: total coils = active + 2 within [active_coils, 110]
    s = dyn_schema.SPRING
    sec = {"active_coils": 5.5}
    assert s.read(sec, "total_coils", "t", si=False) == 7.5
    # a ramp's end: carry for a constant-velocity ramp, rest for any other law
    r = cam_schema.OPENING_RAMP
    assert r.read({}, "end", "r") == "carry" and r.read({"law": "cycloidal"}, "end", "r") == "rest"


def test_table_shape():
    for root in ROOTS:
        for path, f in root.walk():
            assert f.kind in ("float", "int", "choice", "law", "text", "file"), path
            assert f.description, f"{path}: no description"
            if f.numeric and f.read:
                assert f.lo is not None or f.lo_key, f"{path}: no lower limit"
                for k in (f.lo_key, f.hi_key):
                    if k:  # a bound that follows a sibling: the sibling exists in the same section, same unit
                        parent = path.rsplit(".", 1)[0]
                        sib = _all_fields()[f"{parent}.{k}"][1]
                        assert sib.unit == f.unit, path
            if f.when:
                assert f.default is REQUIRED, path


def test_dataclass_defaults_are_the_schema_defaults():
    """One source: the dataclasses take their defaults from the tables (spring_damping_ratio was 0.0 in
    the dataclass, 0.02 in the loader and 0.03 in the YAML)."""
    vt = Valvetrain(name="x", event=None)
    assert vt.spring_damping_ratio == dyn_schema.VALVETRAIN.field("spring_damping_ratio").default == 0.03
    assert vt.spring_elements == 8
    assert vt.follower_mass == dyn_schema.FOLLOWER.si_default("mass_kg")
    r = Reduced(mass=0.5, train_stiffness=1e7, spring_rate=5e4, preload=500.0)
    assert r.seat_stiffness == dyn_schema.REDUCED.field("seat_stiffness_n_per_mm").default * 1e3
    ev = ValveEvent("x", 0.0, load_event(load_yaml(default_config_path()), "exhaust").segments)
    assert ev.rocker_ratio == cam_schema.EVENT.si_default("rocker_ratio") and ev.lash == 0.0
    # what the loader fills in for an absent key is the same default
    cfg = load_yaml(default_config_path())
    c = copy.deepcopy(cfg)
    del c["valvetrains"]["exhaust"]["spring_damping_ratio"]
    del c["valvetrains"]["exhaust"]["gas"]["back_pressure_bar"]
    got = load_valvetrain(c, "exhaust")
    assert got.spring_damping_ratio == vt.spring_damping_ratio
    assert got.gas.back_pressure == dyn_schema.GAS.si_default("back_pressure_bar") == 1.0e5
    assert isinstance(got.gas, Gas)


def test_no_inline_number_checks_left_in_the_loaders():
    for rel in ("valvetrain_twin/dynamics/params.py", "valvetrain_twin/cam/event.py"):
        text = (REPO / rel).read_text()
        assert "check_number(" not in text and "_num(" not in text, rel
    vt_params = (REPO / "valvetrain_twin/vt_params.py").read_text()
    assert "threading" not in vt_params and "check_number" not in vt_params


# --------------------------------------------------------------------- loader and schema agree
def test_every_shipped_key_is_in_the_schema():
    for name, _, _, path, _, f in LEAVES:
        assert f is not None, f"{name}: {path} is not in the schema"
    # the engine keys the loader reads, too
    eng = load_yaml(default_config_path())["engine"]
    for k in dyn_schema.ENGINE.keys():
        assert k in eng


def _holder(vt, path):
    """The loaded object that the field at ``path`` (valvetrains.<v>.<...>) fills."""
    parts = path.split(".")
    if parts[0] == "events":
        return vt.event
    sub = parts[2]
    if sub == "reduced":
        return vt.reduced
    if sub == "camshaft":
        return vt.camshaft
    if sub == "rocker":
        return vt.rocker
    if sub == "springs":
        return vt.springs[int(parts[3])]
    if sub == "gas":
        return vt.gas
    if sub in ("tappet", "pushrod", "crosshead"):
        return getattr(vt, sub)
    return vt


def test_loader_stores_each_shipped_value_as_the_schema_says():
    """YAML value x scale is the SI attribute the field names (for every field with an attribute)."""
    loaded = {}
    checked = 0
    for name, cfg, valve, path, v, f in LEAVES:
        if not f.attr or not f.numeric:
            continue
        vt = loaded.get((name, valve)) or loaded.setdefault((name, valve), load_valvetrain(cfg, valve))
        got = getattr(_holder(vt, path), f.attr)
        assert got == pytest.approx(v * f.scale, rel=1e-12), path
        checked += 1
    assert checked >= 60


def _outside(f: Field, cfg, path):
    """Values just outside each limit of the field at ``path`` (with the limit it violates)."""
    parent = path.rsplit(".", 1)[0]
    node = cfg
    for p in parent.split("."):
        node = node[int(p)] if isinstance(node, list) else node[p]
    lo = node[f.lo_key] if f.lo_key else f.lo
    hi = node[f.hi_key] if f.hi_key else f.hi
    out = []
    if lo is not None:
        out.append((lo if f.lo_open else lo - max(abs(lo) * 1e-3, 1e-3), f"{'>' if f.lo_open else '>='} {lo:g}"))
    if hi is not None:
        out.append((hi if f.hi_open else hi + max(abs(hi) * 1e-3, 1e-3), f"{'<' if f.hi_open else '<='} {hi:g}"))
    return out


def test_a_value_outside_each_limit_is_one_line_naming_the_key():
    n = 0
    for name, cfg, valve, path, v, f in LEAVES:
        if not f.numeric or not f.read:
            continue
        for bad, limit in _outside(f, cfg, path):
            if f.kind == "int":
                bad = int(math.floor(bad) if limit.startswith(">") else math.ceil(bad))
            with pytest.raises(ConfigError) as ei:
                load_valvetrain(_set(cfg, path, bad), valve)
            msg = str(ei.value)
            assert "\n" not in msg and ei.value.path == path, msg
            assert msg.startswith(f"{path} = {float(bad):g}") and "out of range" in msg and limit in msg, msg
            n += 1
    assert n >= 100


BOMB = """
import copy, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (2 * 2 ** 30, 2 * 2 ** 30))   # a runaway repr fails, not the machine
from valvetrain_twin.config import default_config_path, load_yaml
from valvetrain_twin.dynamics import load_valvetrain
from valvetrain_twin.errors import ConfigError
bomb = ["lol"] * 10
for _ in range(8):
    bomb = [bomb] * 10                # 10^9 leaves by reference: what a YAML alias bomb expands to
cfg = load_yaml(default_config_path())
for path in sys.argv[1:]:
    c = copy.deepcopy(cfg)
    node = c
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = bomb
    try:
        load_valvetrain(c, "exhaust")
        print("accepted", path)
    except ConfigError as e:
        print(len(str(e)), path in str(e) or path.rsplit(".", 1)[0] in str(e), path)
"""


def test_an_alias_bomb_value_is_reported_bounded():
    """A value built of shared references is never repr()'d or str()'d whole (in a child process with
    a 2 GiB address-space limit: a regression fails there instead of swapping the machine)."""
    import subprocess
    import sys

    paths = ["valvetrains.exhaust.valve.mass_kg", "events.exhaust.lash_mm", "events.exhaust.opening_ramp.end",
             "valvetrains.exhaust.spring_elements", "events.exhaust.rise.law", "events.exhaust.opening_ramp.law",
             "events.exhaust.description", "valvetrains.exhaust.source", "valvetrains.exhaust.gas"]
    r = subprocess.run([sys.executable, "-c", BOMB, *paths], capture_output=True, text=True, timeout=120,
                       cwd=str(REPO))
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert len(lines) == len(paths)
    for line in lines:
        n, named, path = line.split(" ")
        assert int(n) < 400 and named == "True", line


# -------------------------------------------------------------------------------- ROS descriptors
def test_ros_descriptor_ranges_are_the_schema_ranges(ros_env):
    pytest.importorskip("rcl_interfaces")
    from valvetrain_twin import vt_params

    n = 0
    for name in SHIPPED:
        cfg = load_yaml(default_config_path(name))
        for valve in cfg["valvetrains"]:
            _, leaves = vt_params.describe_leaves(cfg, valve)
            assert {lf.name for lf in leaves} == set(vt_params.numeric_leaves(cfg, valve))
            for lf in leaves:
                f = vt_params.schema_field(cfg, lf.name)
                assert f is not None and lf.checked, lf.name
                d = vt_params.descriptor(lf)
                lo = -math.inf if f.lo_key or f.lo is None else f.lo
                hi = math.inf if f.hi_key or f.hi is None else f.hi
                if f.kind == "int":
                    r = d.integer_range[0]
                    assert (r.from_value, r.to_value) == (math.ceil(lo), math.floor(hi)), lf.name
                else:
                    r = d.floating_point_range[0]
                    assert (r.from_value, r.to_value) == (lo, hi), lf.name
                for end, key, op in ((f.lo, f.lo_key, ">" if f.lo_open else ">="),
                                     (f.hi, f.hi_key, "<" if f.hi_open else "<=")):
                    if key:
                        assert f"{op} {key}" in d.additional_constraints, lf.name
                    elif end is not None:
                        assert f"{op} {end:g}" in d.additional_constraints, lf.name
                if f.extra:
                    assert f.extra in d.additional_constraints
                n += 1
    assert n >= 70


# --------------------------------------------------------------------------------------------- docs
def test_docs_table_is_generated_from_the_schema():
    doc = (REPO / "docs" / "config_schema.md").read_text()
    assert doc == dyn_schema.reference(), \
        "docs/config_schema.md is stale: regenerate it with the command its first lines give"
    assert "config_schema.md" in (REPO / "docs" / "usage.md").read_text()


def test_field_lookup_skips_list_indices():
    vt = dyn_schema.VALVETRAIN
    assert field_at(vt, ["springs", "1", "preload_n"]).key == "preload_n"
    assert field_at(vt, ["contact", "hertz", "width_mm"]).key == "width_mm"
    assert field_at(vt, ["springs", "0", "nope"]) is None and field_at(vt, ["camshaft"]) is None
    assert isinstance(vt.section("springs"), Section) and vt.section("springs").many


def _resolve(path: str):
    """The schema field or section a documented YAML path names (any section form), or None."""
    parts = path.split(".")
    forms = cam_schema.SECTIONS if parts[0] == "events" else dyn_schema.SECTIONS
    for form in forms:
        node = form
        ok = True
        for p in parts[2:]:
            if isinstance(node, Section) and node.many and p.isdigit():
                continue
            node = node.get(p) if isinstance(node, Section) else None
            if node is None:
                ok = False
                break
        if ok:
            return node
    return None


def test_yaml_paths_in_the_docs_and_configs_exist_in_the_schema():
    import re

    pat = re.compile(r"\b(?:valvetrains|events)\.(?:exhaust|intake|paper|<valve>)\.[A-Za-z0-9_.]*[A-Za-z0-9_]")
    files = [REPO / "README.md", REPO / "docs" / "usage.md", *sorted((REPO / "config").glob("*.yaml"))]
    found = 0
    for f in files:
        for path in set(pat.findall(f.read_text())):
            assert _resolve(path) is not None, f"{f.name}: {path} is not a key of the config schema"
            found += 1
    assert found >= 5
