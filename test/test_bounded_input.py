"""Bounded parsing (issue 11 item 1): a few hundred bytes of YAML aliases must not hang anything.

The "billion laughs" document below is 9 levels of 9 aliases: safe_load builds it at once out of
shared references, but any walk or repr of it (an error message with {value!r}) visits 9^9 leaves.
Every entry point that parses YAML refuses aliases in one line, and error messages show a bounded
repr, so each case below ends in well under a second.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from valvetrain_twin.config import MAX_REPR, brepr, load_config, parse_override, safe_yaml
from valvetrain_twin.errors import ConfigError

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8))


def test_the_bomb_is_small_and_would_blow_up():
    import yaml

    assert len(BOMB) < 400
    data = yaml.safe_load(BOMB)          # plain safe_load accepts it: shared references, 9^9 leaves
    assert data["i"][0][0][0][0][0][0][0][0][0] == "x"


def test_safe_yaml_refuses_aliases_with_one_line():
    t = time.monotonic()
    with pytest.raises(ConfigError, match=r"YAML alias \*a at line 2: aliases are not accepted"):
        safe_yaml(BOMB)
    assert time.monotonic() - t < 1.0
    assert safe_yaml("a: [1, 2]\nb: {c: 3}") == {"a": [1, 2], "b": {"c": 3}}


def test_bomb_config_file_and_override_are_refused(tmp_path):
    p = tmp_path / "bomb.yaml"
    p.write_text(BOMB, encoding="utf-8")
    with pytest.raises(ConfigError, match="aliases are not accepted"):
        load_config(p)
    with pytest.raises(ConfigError, match="aliases are not accepted"):
        parse_override("valvetrains.exhaust.valve.mass_kg=" + BOMB.replace("\n", "\n"))
    big = tmp_path / "big.yaml"
    big.write_bytes(b"a: 1\n" + b"#" * (5 * 2 ** 20))
    with pytest.raises(ConfigError, match="larger than the 1 MiB"):
        load_config(big)


def test_bounded_repr_of_a_shared_structure():
    x: list = ["x"] * 9
    for _ in range(8):
        x = [x] * 9                       # 9^9 leaves by reference, as the bomb builds
    t = time.monotonic()
    r = brepr({"overrides": x})
    assert time.monotonic() - t < 0.1 and len(r) <= MAX_REPR and "..." in r


def test_simulate_with_a_bomb_config_is_one_line_and_quick(tmp_path):
    p = tmp_path / "bomb.yaml"
    p.write_text(BOMB, encoding="utf-8")
    t = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "simulate", "--rpm", "2100", "--config", str(p)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "aliases are not accepted" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) <= 3
    assert time.monotonic() - t < 60.0         # was > 120 s and 2.19 GB


def test_a_derived_message_carrying_the_bomb_does_not_hang_the_monitor():
    """monitor_node loads the cam event named by valvetrain/derived (config_file, overrides): the bomb in
    an override is refused there, and the monitor runs unweighted and says why."""
    from valvetrain_twin.monitor.harmonics import cam_orders_from_derived

    t = time.monotonic()
    amps, why = cam_orders_from_derived({"valve": "exhaust",
                                         "overrides": ["valvetrains.exhaust.valve.mass_kg=" + BOMB]})
    assert amps is None and "aliases are not accepted" in why
    assert time.monotonic() - t < 2.0


def test_runtime_config_paths_only_under_the_allowed_roots(tmp_path):
    """A config file named at runtime (a parameter change, a derived message) must lie under the
    node's roots: the shipped config folder, the working directory, the extra roots; a symlink that
    leads out is outside."""
    from valvetrain_twin.config import PACKAGE_CONFIG_DIR, check_config_path, config_roots
    from valvetrain_twin.errors import ConfigError

    inside = tmp_path / "bench" / "engine.yaml"
    inside.parent.mkdir()
    inside.write_text("x: 1\n")
    roots = config_roots([tmp_path / "bench"])
    assert check_config_path(inside, roots) == inside.resolve()
    assert check_config_path(PACKAGE_CONFIG_DIR / "dmu_engine.yaml", roots).name == "dmu_engine.yaml"
    with pytest.raises(ConfigError, match="outside the folders this node reads configs from"):
        check_config_path("/etc/passwd", roots)
    (tmp_path / "bench" / "escape.yaml").symlink_to("/etc/passwd")
    with pytest.raises(ConfigError, match="allowed_config_roots"):
        check_config_path(tmp_path / "bench" / "escape.yaml", roots)
    with pytest.raises(ConfigError, match="outside"):
        check_config_path(tmp_path / "bench" / ".." / "other.yaml", roots)


def test_override_lists_are_bounded():
    """20,000 `set` items held sim_node's executor for 10.7 s: more than MAX_OVERRIDES are refused at once."""
    from valvetrain_twin.config import MAX_OVERRIDE_CHARS, MAX_OVERRIDES, load_config
    from valvetrain_twin.errors import ConfigError

    t = time.monotonic()
    with pytest.raises(ConfigError, match="20,000 overrides: more than the 1,000"):
        load_config(None, ["valvetrains.exhaust.valve.mass_kg=0.2"] * 20000)
    assert time.monotonic() - t < 1.0
    assert MAX_OVERRIDES == 1000
    with pytest.raises(ConfigError, match=f"at most {MAX_OVERRIDE_CHARS} characters"):
        load_config(None, ["valvetrains.exhaust.valve.mass_kg=" + "1" * MAX_OVERRIDE_CHARS])
    data, _ = load_config(None, ["valvetrains.exhaust.valve.mass_kg=0.2"] * MAX_OVERRIDES)
    assert data["valvetrains"]["exhaust"]["valve"]["mass_kg"] == 0.2


def test_a_derived_message_naming_a_file_outside_the_roots_is_not_read(tmp_path):
    from valvetrain_twin.config import config_roots
    from valvetrain_twin.monitor.harmonics import cam_orders_from_derived

    roots = config_roots()
    amps, why = cam_orders_from_derived({"valve": "exhaust", "config_file": "/etc/passwd"}, roots=roots)
    assert amps is None and "outside the folders" in why
    amps, why = cam_orders_from_derived({"valve": "exhaust", "overrides": "not a list"}, roots=roots)
    assert amps is None and "not a list of strings" in why
    amps, _ = cam_orders_from_derived({"valve": "exhaust"}, roots=roots)   # the shipped config: weighed
    assert amps is not None and amps.size > 10


def test_a_node_started_in_the_root_folder_does_not_open_the_whole_file_system(monkeypatch):
    from valvetrain_twin.config import check_config_path, config_roots
    from valvetrain_twin.errors import ConfigError

    monkeypatch.chdir("/")
    roots = config_roots()
    assert all(str(r) != "/" for r in roots)
    with pytest.raises(ConfigError, match="outside"):
        check_config_path("/etc/passwd", roots)
