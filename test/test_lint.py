"""ruff (pinned in constraints.txt, configured in ruff.toml) passes on the whole repository."""

from __future__ import annotations

import pytest

from _tools import REPO, require_tool, run_tool


def _ruff(*args, cwd=REPO):
    return run_tool("ruff", *args, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def have_ruff():
    require_tool("ruff")


def test_ruff_passes(have_ruff):
    out = _ruff("check", "--no-cache", ".")
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]


def test_ruff_uses_the_repository_config(have_ruff, tmp_path):
    """The check above is not vacuous: with ruff.toml, an unused import in a file is found."""
    (tmp_path / "ruff.toml").write_text((REPO / "ruff.toml").read_text())
    (tmp_path / "bad.py").write_text("import os\n\n\ndef f():\n    try:\n        pass\n    except Exception:\n        pass\n")
    out = _ruff("check", "--no-cache", "--output-format", "concise", ".", cwd=tmp_path)
    assert out.returncode == 1
    assert "F401" in out.stdout and "BLE001" in out.stdout
