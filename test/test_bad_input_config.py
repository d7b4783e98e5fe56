"""Bad configuration input (issue 6 §1, config rows): every fault is a one-line error naming the YAML path.

Two layers of tests, for both shipped engine configs (config/dmu_engine.yaml, config/paper_fig2b.yaml)
and both their sections (``events:`` read by the cam layer, ``valvetrains:`` by the dynamics layer):

* an in-process sweep over **every numeric value** of both sections: NaN, +inf, -inf, a string and
  (for every quantity that must be positive) zero and a negative value must each raise ConfigError
  whose message contains the dotted YAML path of that value;
* the same faults through the real command line (``python -m valvetrain_twin.cli`` in a subprocess)
  for ``profile --config``, ``simulate --config`` and ``float-speed --config``, from a broken YAML
  file and from ``--set``: non-zero exit (2), stderr exactly one line ``valvetrain-twin: error: ...``
  naming the fault and the YAML path, no traceback.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from valvetrain_twin.config import load_yaml
from valvetrain_twin.errors import ConfigError, TwinError

REPO = Path(__file__).resolve().parent.parent
CONFIGS = ("dmu_engine.yaml", "paper_fig2b.yaml")

#: numeric keys that may be zero (documented in docs/reliability.md): damping, lash, dwell, an absent
#: follower / retainer mass, gas back pressure; ramps are "no ramp" when height and angle are both 0.
ZERO_OK = ("damping", "lash_mm", "dwell_cam_deg", "follower.mass_kg", "retainer_mass_kg",
           "back_pressure_bar", "poisson_ratio", "preload_n")
#: numeric keys that may be negative: a crank angle of the event start (before TDC)
NEGATIVE_OK = ("open_crank_deg",)


# ----------------------------------------------------------------------------------------- helpers
def config_path(name: str) -> Path:
    p = REPO / "config" / name
    assert p.is_file(), f"config/{name} is missing from the tree"  # shipped: a missing one fails, not skips
    return p


def valves(cfg: dict) -> list[str]:
    """Valves defined in both sections (the dynamics layer needs both)."""
    ev = cfg.get("events") or {}
    vt = cfg.get("valvetrains") or {}
    both = [v for v in vt if v in ev]
    assert both, "a config must define at least one valve in both events: and valvetrains:"
    return both


def numeric_leaves(node, path: str):
    """(dotted path, value) of every int/float leaf under ``node`` (list items by index)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from numeric_leaves(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from numeric_leaves(v, f"{path}.{i}")
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path, node


def set_path(cfg: dict, path: str, value) -> dict:
    out = copy.deepcopy(cfg)
    parts = path.split(".")
    node = out
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


def rename_key(cfg: dict, path: str, new: str) -> dict:
    out = copy.deepcopy(cfg)
    parts = path.split(".")
    node = out
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    node[new] = node.pop(parts[-1])
    return out


def load_section(cfg: dict, section: str, valve: str):
    if section == "events":
        from valvetrain_twin.cam.event import load_event

        return load_event(cfg, valve)
    from valvetrain_twin.dynamics import load_valvetrain

    return load_valvetrain(cfg, valve)


def cli(*args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> str:
    """Non-zero exit 2, stderr = one line 'valvetrain-twin: error: ...' holding every needle."""
    assert r.returncode == 2, f"exit {r.returncode}\nstdout: {r.stdout}\nstderr: {r.stderr}"
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"stderr is not one line:\n{r.stderr}"
    line = lines[0]
    assert line.startswith("valvetrain-twin: error: "), line
    for n in needles:
        assert n in line, f"{n!r} not in {line!r}"
    return line


def registered_commands() -> set[str]:
    from valvetrain_twin.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "command")  # noqa: SLF001 - argparse internals
    return set(sub.choices)


# ----------------------------------------------------------------- in-process sweep of every value
def _sweep_cases():
    for name in CONFIGS:
        for section in ("events", "valvetrains"):
            yield pytest.param(name, section, id=f"{name}-{section}")


@pytest.mark.parametrize("name,section", list(_sweep_cases()))
def test_every_numeric_value_rejects_nan_inf_string(name, section):
    cfg = load_yaml(config_path(name))
    n = 0
    for valve in valves(cfg):
        load_section(cfg, section, valve)  # the shipped value loads
        for path, v in numeric_leaves(cfg[section][valve], f"{section}.{valve}"):
            for bad in (math.nan, math.inf, -math.inf, "12 mm"):
                with pytest.raises(ConfigError) as ei:
                    load_section(set_path(cfg, path, bad), section, valve)
                assert path in str(ei.value), f"{path} = {bad!r}: message does not name the path: {ei.value}"
                assert ei.value.path == path
                msg = str(ei.value)
                assert ("finite" in msg) if isinstance(bad, float) else ("expected a number" in msg or "whole" in msg)
                n += 1
    assert n >= 4 * 5  # the sweep really ran over the section's values


@pytest.mark.parametrize("name,section", list(_sweep_cases()))
def test_every_positive_quantity_rejects_zero_and_negative(name, section):
    """Masses, stiffnesses, rates, lifts, angles, lengths, ratios: 0 and < 0 are refused, naming the path
    (a ramp's height or angle alone at 0 is refused naming the ramp: both 0 means 'no ramp')."""
    cfg = load_yaml(config_path(name))
    checked = []
    for valve in valves(cfg):
        for path, v in numeric_leaves(cfg[section][valve], f"{section}.{valve}"):
            if any(path.endswith(k) or f".{k}" in path for k in NEGATIVE_OK):
                continue
            bads = [-abs(v) if v else -1.0]
            if not any(k in path for k in ZERO_OK):
                bads.append(0 if isinstance(v, int) else 0.0)
            for bad in bads:
                try:
                    load_section(set_path(cfg, path, bad), section, valve)
                except ConfigError as exc:
                    parent = path.rsplit(".", 1)[0]
                    assert path in str(exc) or (parent in str(exc) and "ramp" in parent), \
                        f"{path} = {bad}: message does not name the path: {exc}"
                else:
                    pytest.fail(f"{path} = {bad!r} was accepted")
                checked.append(path)
    assert len(checked) >= 10


@pytest.mark.parametrize("name", CONFIGS)
def test_unknown_key_in_each_section_has_did_you_mean(name):
    cfg = load_yaml(config_path(name))
    for valve in valves(cfg):
        for section in ("events", "valvetrains"):
            # every mapping key of the section, misspelt by one letter, in turn
            paths = [p for p, _ in numeric_leaves(cfg[section][valve], f"{section}.{valve}")]
            for path in paths:
                key = path.rsplit(".", 1)[1]
                if key.isdigit():
                    continue
                typo = key[:-1] + ("x" if key[-1] != "x" else "y")
                with pytest.raises(ConfigError) as ei:
                    load_section(rename_key(cfg, path, typo), section, valve)
                msg = str(ei.value)
                bad_path = path.rsplit(".", 1)[0] + "." + typo
                assert bad_path in msg and "unknown key" in msg, msg
                assert f"did you mean {key!r}" in msg, msg


@pytest.mark.parametrize("name", CONFIGS)
def test_preload_beyond_solid_force_is_named(name):
    cfg = load_yaml(config_path(name))
    seen = 0
    for valve in valves(cfg):
        springs = cfg["valvetrains"][valve].get("springs")
        if springs is None:
            continue  # reduced (paper) form: no spring geometry, no solid force
        springs = springs if isinstance(springs, list) else [springs]
        for i, s in enumerate(springs):
            fsolid = s["rate_n_per_mm"] * (s["free_length_mm"] - s["solid_length_mm"])
            path = f"valvetrains.{valve}.springs.{i}.preload_n" if isinstance(cfg["valvetrains"][valve]["springs"], list) \
                else f"valvetrains.{valve}.springs.preload_n"
            with pytest.raises(ConfigError) as ei:
                load_section(set_path(cfg, path, round(fsolid * 1.05, 1)), "valvetrains", valve)
            msg = str(ei.value)
            assert "solid" in msg and f"valvetrains.{valve}.springs" in msg, msg
            seen += 1
    if not seen:
        pytest.skip(f"{name}: no spring geometry (reduced parameters only)")


@pytest.mark.parametrize("name", CONFIGS)
def test_cam_law_that_does_not_close(name):
    from valvetrain_twin.errors import CompositionError

    cfg = load_yaml(config_path(name))
    for valve in valves(cfg):
        ev = cfg["events"][valve]
        if "rise" not in ev:
            continue  # a measured lift table closes by construction
        bad = set_path(cfg, f"events.{valve}.return", dict(ev["return"], lift_mm=ev["rise"]["lift_mm"] * 0.8))
        with pytest.raises(CompositionError) as ei:
            load_section(bad, "events", valve)
        assert f"events.{valve}" in str(ei.value) and "does not close" in str(ei.value)
        # the dynamics layer reports the same fault, not a later numerical failure
        with pytest.raises(TwinError, match="does not close"):
            load_section(bad, "valvetrains", valve)


# --------------------------------------------------------------------- through the command line
#: how each command is called with a config (valve name substituted)
COMMAND_ARGS = {
    "profile": ["profile", "--event", "{valve}"],
    "simulate": ["simulate", "--valve", "{valve}", "--rpm", "1500", "--csv", "{out}/samples.csv"],
    "float-speed": ["float-speed", "--valve", "{valve}"],
}
#: sections each command reads (profile is kinematic: it never reads valvetrains:)
COMMAND_SECTIONS = {"profile": ("events",), "simulate": ("events", "valvetrains"),
                    "float-speed": ("events", "valvetrains")}


def _cmd(command: str, valve: str, out: Path) -> list[str]:
    # every command exists: a missing one must fail here, not skip
    assert command in registered_commands(), f"`valvetrain-twin {command}` is not registered"
    return [a.format(valve=valve, out=out) for a in COMMAND_ARGS[command]]


def _first_leaf(cfg, section, valve, key_end: str) -> str:
    for p, _ in numeric_leaves(cfg[section][valve], f"{section}.{valve}"):
        if p.endswith(key_end):
            return p
    pytest.skip(f"no {key_end} under {section}.{valve}")


def _cli_faults(cfg: dict, valve: str, section: str):
    """(label, file-edit or None, --set items, needles) of the config faults of one section."""
    if section == "events":
        lift = _first_leaf(cfg, "events", valve, "rise.lift_mm")
        angle = _first_leaf(cfg, "events", valve, "rise.angle_cam_deg")
        ev = cfg["events"][valve]
        yield "unknown-key-file", rename_key(cfg, lift, "lift_mmm"), [], [lift + "m", "unknown key", "did you mean 'lift_mm'"]
        yield "unknown-key-set", None, [lift[:-1] + "=3"], [lift[:-1], "unknown key", "did you mean 'lift_mm'"]
        yield "wrong-type", None, [f"{lift}=twelve"], [lift, "expected a number"]
        yield "zero-lift", None, [f"{lift}=0"], [lift, "out of range", "> 0"]
        yield "negative-angle", None, [f"{angle}=-30"], [angle, "out of range"]
        yield "nan-file", set_path(cfg, lift, math.nan), [], [lift, "finite"]
        yield "inf-set", None, [f"{angle}=.inf"], [angle, "finite"]
        yield "not-closing", None, [f"+events.{valve}.return.lift_mm={ev['rise']['lift_mm'] * 0.8:g}"], \
            [f"events.{valve}", "does not close"]
    else:
        base = f"valvetrains.{valve}"
        mass = _first_leaf(cfg, "valvetrains", valve, "valve.mass_kg") if "valve" in cfg["valvetrains"][valve] \
            else _first_leaf(cfg, "valvetrains", valve, "reduced.mass_kg")
        stiff = next(p for p, _ in numeric_leaves(cfg["valvetrains"][valve], base) if "stiffness" in p)
        yield "unknown-key-file", rename_key(cfg, mass, "mass_kgg"), [], [mass + "g", "unknown key", "did you mean 'mass_kg'"]
        yield "unknown-key-set", None, [f"{mass[:-3]}=0.2"], [mass[:-3], "unknown key", "did you mean 'mass_kg'"]
        yield "wrong-type", None, [f"{mass}=[0.2]"], [mass, "expected a number"]
        yield "negative-mass", None, [f"{mass}=-0.2"], [mass, "out of range", ">= 0.0001 kg"]
        yield "zero-stiffness", None, [f"{stiff}=0"], [stiff, "out of range", "> 0"]
        yield "nan-set", None, [f"{mass}=.nan"], [mass, "finite"]
        yield "inf-file", set_path(cfg, stiff, math.inf), [], [stiff, "finite"]
        springs = cfg["valvetrains"][valve].get("springs")
        if springs is not None:
            s0 = springs[0] if isinstance(springs, list) else springs
            sp = f"{base}.springs.0" if isinstance(springs, list) else f"{base}.springs"
            fsolid = s0["rate_n_per_mm"] * (s0["free_length_mm"] - s0["solid_length_mm"])
            yield "preload-beyond-solid", None, [f"{sp}.preload_n={fsolid * 1.05:.1f}"], [sp, "solid"]


def _cli_cases():
    for name in CONFIGS:
        for command in COMMAND_ARGS:
            for section in COMMAND_SECTIONS[command]:
                yield pytest.param(name, command, section, id=f"{name}-{command}-{section}")


@pytest.mark.parametrize("name,command,section", list(_cli_cases()))
def test_cli_config_faults(name, command, section, tmp_path):
    cfg_file = config_path(name)
    cfg = load_yaml(cfg_file)
    valve = valves(cfg)[0]
    args = _cmd(command, valve, tmp_path / "out")
    n = 0
    for label, edited, sets, needles in _cli_faults(cfg, valve, section):
        f = cfg_file
        if edited is not None:
            f = tmp_path / f"{label}.yaml"
            f.write_text(yaml.safe_dump(edited, sort_keys=False), encoding="utf-8")
        extra = [x for s in sets for x in ("--set", s)]
        r = cli(*args, "--config", f, *extra, cwd=tmp_path)
        assert_one_line_error(r, *needles)
        n += 1
    assert n >= 7
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir()), \
        "a refused config must not leave output behind"


@pytest.mark.parametrize("command", list(COMMAND_ARGS))
def test_cli_missing_and_malformed_config_file(command, tmp_path):
    args = _cmd(command, "exhaust", tmp_path / "out")
    missing = tmp_path / "no_such_dir" / "engine.yaml"
    assert_one_line_error(cli(*args, "--config", missing, cwd=tmp_path), str(missing), "does not exist")
    bad = tmp_path / "broken.yaml"
    bad.write_text("events:\n  exhaust:\n    rise: {law: cycloidal, lift_mm: 9.8\n    return: []\n", encoding="utf-8")
    assert_one_line_error(cli(*args, "--config", bad, cwd=tmp_path), str(bad), "malformed YAML", "line ")
    tabbed = tmp_path / "tabs.yaml"
    tabbed.write_text("events:\n\texhaust: 1\n", encoding="utf-8")
    assert_one_line_error(cli(*args, "--config", tabbed, cwd=tmp_path), "malformed YAML", "line 2")
    notmap = tmp_path / "list.yaml"
    notmap.write_text("- 1\n- 2\n", encoding="utf-8")
    assert_one_line_error(cli(*args, "--config", notmap, cwd=tmp_path), str(notmap), "mapping")
    folder = tmp_path / "a_folder.yaml"
    folder.mkdir()
    assert_one_line_error(cli(*args, "--config", folder, cwd=tmp_path), "not a file")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00events")
    r = cli(*args, "--config", binary, cwd=tmp_path)
    assert_one_line_error(r, str(binary))


def test_cli_set_syntax_errors(tmp_path):
    base = ["profile", "--event", "exhaust", "--config", config_path("dmu_engine.yaml")]
    assert_one_line_error(cli(*base, "--set", "events.exhaust.rise.lift_mm", cwd=tmp_path), "expected key=value")
    assert_one_line_error(cli(*base, "--set", "events..rise=1", cwd=tmp_path), "empty key")
    assert_one_line_error(cli(*base, "--set", "events.exhaust.rise.lift_mm.x=1", cwd=tmp_path),
                          "is a value, not a section")
    assert_one_line_error(cli(*base, "--set", "events.exhuast.rise.lift_mm=1", cwd=tmp_path),
                          "events.exhuast", "did you mean 'exhaust'")
    assert_one_line_error(cli("profile", "--event", "exhuast", "--config", config_path("dmu_engine.yaml"),
                              cwd=tmp_path), "events.exhuast", "did you mean 'exhaust'")


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--rpm", "2.5e-300"], "below 1 rpm"),
    (["simulate", "--rpm", "1500", "--set", "valvetrains.exhaust.valve.mass_kg=1.0e-30"], "mass_kg"),
    (["simulate", "--rpm", "1500", "--set", "valvetrains.exhaust.springs.0.mass_kg=1.0e-9"], "mass_kg"),
])
def test_implausibly_small_speed_and_mass_are_refused(argv, needle, capsys):
    """rpm 2.5e-300 and a valve mass of 1e-30 kg were accepted (issue 11 §8)."""
    from valvetrain_twin.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
