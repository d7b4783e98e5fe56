"""mypy (pinned in constraints.txt, configured in mypy.ini) passes on the ROS-free core: cam, dynamics,
monitor, analysis."""

from __future__ import annotations

import configparser

import pytest

from _tools import REPO, require_tool, run_tool

CORE = ("cam", "dynamics", "monitor", "analysis")


def _mypy(*args):
    return run_tool("mypy", *args)


@pytest.fixture(scope="module")
def have_mypy():
    require_tool("mypy")


@pytest.mark.slow   # ~15 s of CPU with a cold cache (.mypy_cache), 2-5 s warm
def test_mypy_passes_on_the_core(have_mypy):
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "mypy.ini")
    files = {f.strip() for f in cfg["mypy"]["files"].split(",")}
    assert files == {f"valvetrain_twin/{p}" for p in CORE}, "mypy.ini checks the whole core"
    out = _mypy("--config-file", "mypy.ini")
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "Success" in out.stdout


def test_mypy_uses_the_repository_config(have_mypy, tmp_path):
    """The check above is not vacuous: with mypy.ini, a wrong return type and a None slip are found."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f(x: int) -> str:\n    return x\n\n\ndef g(s: str | None) -> int:\n    return len(s)\n")
    out = _mypy("--config-file", str(REPO / "mypy.ini"), str(bad))    # the repository's cache: warm
    assert out.returncode == 1, out.stdout
    assert "[return-value]" in out.stdout and "[arg-type]" in out.stdout
