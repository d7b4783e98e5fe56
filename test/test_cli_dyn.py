"""The dynamics commands (simulate, sweep, float-speed): the valvetrain picked from a config, output
paths checked before the run, and the shared helpers of commands/_common.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from valvetrain_twin.commands._common import check_output_file, pick_valve, save_figure
from valvetrain_twin.config import load_yaml
from valvetrain_twin.errors import ConfigError, InputError

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "config" / "paper_fig2b.yaml"
DMU = REPO / "config" / "dmu_engine.yaml"


def cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


def test_single_valvetrain_config_needs_no_valve_option():
    """Before: `simulate/float-speed --config config/paper_fig2b.yaml` failed with
    'valvetrains.exhaust: no such valvetrain' unless --valve paper was given."""
    r = cli("simulate", "--config", PAPER, "--rpm", 1500, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["valve"] == "paper"
    r = cli("float-speed", "--config", PAPER, "--rpm-from", 1000, "--rpm-to", 1500, "--rpm-step", 250, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["valve"] == "paper"


def test_several_valvetrains_default_exhaust_or_list_the_names(tmp_path):
    cfg = load_yaml(DMU)
    assert pick_valve(cfg, None) == "exhaust" and pick_valve(cfg, "intake") == "intake"
    cfg["valvetrains"] = {"left": cfg["valvetrains"]["exhaust"], "right": cfg["valvetrains"]["intake"]}
    with pytest.raises(ConfigError, match=r"valvetrains\.exhaust: no such valvetrain .*defined: left, right.*--valve"):
        pick_valve(cfg, None)
    f = tmp_path / "two.yaml"
    f.write_text(yaml.safe_dump(cfg), encoding="utf-8")
    r = cli("simulate", "--config", f, "--rpm", 1500)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "defined: left, right" in r.stderr and "--valve NAME" in r.stderr
    r = cli("simulate", "--config", f, "--rpm", 1500, "--valve", "lefft")
    assert "did you mean 'left'" in r.stderr and r.returncode == 2


def _no_run(monkeypatch):
    """Make the simulation entry points fail loudly: a command that checks its outputs first never calls them."""
    import valvetrain_twin.dynamics as dyn

    calls = []

    def boom(*a, **k):
        calls.append(a)
        raise AssertionError("the simulation ran before the output path was checked")

    monkeypatch.setattr(dyn, "simulate", boom)
    monkeypatch.setattr(dyn, "sweep", boom)
    return calls


@pytest.mark.parametrize("argv", [
    ["simulate", "--config", str(DMU), "--rpm", "1500", "--plot", "{bad}/x.png"],
    ["simulate", "--config", str(DMU), "--rpm", "1500", "--csv", "{bad}/x.csv"],
    ["simulate", "--config", str(DMU), "--rpm", "1500", "--csv", "{dir}"],
    ["sweep", "--config", str(DMU), "--rpm-from", "1000", "--rpm-to", "1200", "--rpm-step", "100",
     "--processes", "1", "--plot", "{bad}/x.png"],
])
def test_output_paths_are_checked_before_the_run(tmp_path, monkeypatch, capsys, argv):
    """Before: `sweep --plot BAD` / `simulate --plot/--csv BAD` failed only after the whole run."""
    from valvetrain_twin.cli import main

    calls = _no_run(monkeypatch)
    argv = [a.format(bad=tmp_path / "no" / "such", dir=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("valvetrain-twin: error: ") and "cannot write the file" in err[0]
    assert calls == []


def test_check_output_file_leaves_files_alone(tmp_path):
    old = tmp_path / "old.csv"
    old.write_text("keep me")
    assert check_output_file(old, "--csv") == old and old.read_text() == "keep me"
    new = tmp_path / "new.png"
    check_output_file(new, "--plot")
    assert not new.exists()
    with pytest.raises(InputError, match=r"--plot .*: cannot write the file \(it is a folder\)"):
        check_output_file(tmp_path, "--plot")
    with pytest.raises(InputError, match=r"--csv '/proc/x/y.csv': cannot write the file"):
        check_output_file("/proc/x/y.csv", "--csv")


def test_save_figure_writes_or_names_the_option(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())    # figures other tests of the session may hold
    fig = plt.figure()
    p = save_figure(fig, tmp_path / "a.png", "--plot")
    assert p.read_bytes()[:4] == b"\x89PNG" and set(plt.get_fignums()) == before
    fig = plt.figure()
    with pytest.raises(InputError, match=r"--plot '.*/no/a.png': cannot write the file"):
        save_figure(fig, tmp_path / "no" / "a.png", "--plot")
    assert set(plt.get_fignums()) == before   # closed on failure too
