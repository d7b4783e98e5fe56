"""One source for each default (issue 12): crank_publisher's parameters live in
valvetrain_twin/crank_params.py; the node declares them from there, build_profile and Imperfections take
their defaults from there, config/crank_publisher.yaml lists the same values, and config/twin.yaml's
crank_publisher section holds only the twin's declared choices, its speeds those the demo computes from
the engine config. sim_node.yaml lists sim_node's declared defaults. Each test fails when two disagree."""

from __future__ import annotations

import ast
import inspect
from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from valvetrain_twin import crank_profile as cp
from valvetrain_twin.crank_params import IMPERFECTION_KEYS, PROFILE_KEYS, crank_defaults

REPO = Path(__file__).resolve().parent.parent
#: the twin's choices in config/twin.yaml's crank_publisher section (every other key: the default)
TWIN_CRANK_CHOICES = {"readings_per_message", "low_rpm", "high_rpm", "period_s", "duration",
                      "wait_for_subscribers", "wait_timeout_s"}


def _ros_params(name: str, node: str) -> dict:
    return yaml.safe_load((REPO / "config" / name).read_text())[node]["ros__parameters"]


def _same(a, b) -> bool:
    """Equal and of the same ROS type (a double written 700 in YAML would be an integer parameter)."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b and type(a) is type(b)


def test_crank_publisher_yaml_lists_every_default():
    filed = _ros_params("crank_publisher.yaml", "crank_publisher")
    default = crank_defaults()
    assert set(filed) == set(default), "config/crank_publisher.yaml lists every crank_publisher parameter"
    bad = {k: (filed[k], default[k]) for k in default if not _same(filed[k], default[k])}
    assert not bad, f"config/crank_publisher.yaml differs from valvetrain_twin/crank_params.py: {bad}"


def test_profile_and_imperfection_defaults_are_the_nodes():
    sig = inspect.signature(cp.build_profile).parameters
    d = crank_defaults()
    assert set(PROFILE_KEYS) == set(sig) - {"name"}
    for k in PROFILE_KEYS:
        got = sig[k].default
        assert (list(got) if isinstance(got, tuple) else got) == d[k], k
    assert {f.name: f.default for f in fields(cp.Imperfections)} == {k: d[k] for k in IMPERFECTION_KEYS}
    # the default sweep is idle of the shipped engine up to past its overspeed
    eng = yaml.safe_load((REPO / "config" / "dmu_engine.yaml").read_text())["engine"]
    assert d["low_rpm"] == eng["idle_speed_rpm"] and d["high_rpm"] > eng["overspeed_rpm"]
    prof = cp.build_profile("sweep")
    assert prof.speeds.min() == pytest.approx(d["low_rpm"] * cp.RPM) and prof.speeds.max() == pytest.approx(
        d["high_rpm"] * cp.RPM)


def test_crank_publisher_declares_only_from_the_table():
    """No parameter of the node has a literal default of its own in the node file."""
    tree = ast.parse((REPO / "valvetrain_twin/ros/crank_publisher.py").read_text())
    calls = [n.func.id if isinstance(n.func, ast.Name) else getattr(n.func, "attr", "")
             for n in ast.walk(tree) if isinstance(n, ast.Call)]
    assert "declare_all" in calls and "declare" not in calls and "declare_parameter" not in calls


def test_twin_yaml_crank_section_is_the_demos_choice_and_otherwise_the_defaults():
    from valvetrain_twin.demo import crank_params_for, valvetrain_derived

    twin = _ros_params("twin.yaml", "crank_publisher")
    default = crank_defaults()
    assert set(twin) <= set(default)
    extra = {k: v for k, v in twin.items() if k not in TWIN_CRANK_CHOICES and not _same(v, default[k])}
    assert not extra, f"config/twin.yaml sets crank_publisher parameters away from their defaults: {extra}"
    assert TWIN_CRANK_CHOICES <= set(twin)
    demo = crank_params_for("overspeed", twin["duration"], valvetrain_derived())
    for k in ("profile", "low_rpm", "period_s", "duration"):
        assert twin[k] == demo[k], k
    assert twin["high_rpm"] == pytest.approx(demo["high_rpm"], abs=0.5)   # written rounded to the rpm


def _declared_defaults(path: Path) -> dict:
    """{name: literal default} of every ``declare(self, "name", default, ...)`` call in a node file."""
    out = {}
    for n in ast.walk(ast.parse(path.read_text())):
        if (isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "declare" and len(n.args) >= 3
                and isinstance(n.args[1], ast.Constant)):
            try:
                out[n.args[1].value] = ast.literal_eval(n.args[2])
            except ValueError:          # a named constant (e.g. TRACK_TAU_S): resolved below
                out[n.args[1].value] = n.args[2]
    return out


def test_sim_node_yaml_and_twin_yaml_agree_with_the_node():
    from valvetrain_twin import live_sim

    src = REPO / "valvetrain_twin/ros/sim_node.py"
    declared = _declared_defaults(src)
    # the names among the defaults: a ROS-free constant, and SimNode's own keyword defaults (standalone)
    names = {"TRACK_TAU_S": live_sim.TRACK_TAU_S, "int": int, "float": float}
    init = next(n for n in ast.walk(ast.parse(src.read_text()))
                if isinstance(n, ast.FunctionDef) and n.name == "__init__")
    args = init.args.args[len(init.args.args) - len(init.args.defaults):]
    names.update({a.arg: ast.literal_eval(d) for a, d in zip(args, init.args.defaults)})
    for k, v in list(declared.items()):
        if isinstance(v, ast.AST):
            declared[k] = eval(compile(ast.Expression(v), "sim_node", "eval"), dict(names))
    filed = _ros_params("sim_node.yaml", "sim_node")
    bad = {k: (v, declared.get(k)) for k, v in filed.items() if not _same(v, declared.get(k))}
    assert not bad, f"config/sim_node.yaml differs from sim_node's declared defaults: {bad}"
    twin = _ros_params("twin.yaml", "sim_node")
    bad = {k: (v, declared.get(k)) for k, v in twin.items() if k != "model" and not _same(v, declared.get(k))}
    assert not bad, f"config/twin.yaml sim_node section: only `model` is the twin's choice: {bad}"


def test_one_table_of_config_units():
    """A study factor's unit and sim_node's parameter descriptors read one table (valvetrain_twin.units)."""
    from valvetrain_twin import units, vt_params
    from valvetrain_twin.config import load_yaml
    from valvetrain_twin.studies import study

    assert vt_params.unit_of is units.unit_of and study.unit_of is units.unit_of
    for name in ("exhaust_doe.yaml", "exhaust_tolerance_mc.yaml"):
        path = REPO / "config" / "studies" / name
        raw = load_yaml(path)
        factors = study.parse_study(raw, path).factors
        assert factors
        for f in factors:
            given = (raw["factors"].get(f.name) or {}).get("unit") if isinstance(raw["factors"], dict) else None
            assert f.unit == (given or units.unit_of(f.path)), f.path
    assert units.unit_of("valvetrains.exhaust.springs.0.rate_n_per_mm") == "N/mm"
    assert units.unit_of("blend_fraction") == units.unit_of("x_fraction") == "-" and units.unit_of("lift") == ""
