"""Run a pinned checker of the repository (ruff, mypy) as ``python -m NAME`` from the repository root."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def run_tool(name: str, *args: str, cwd: Path = REPO, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", name, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=str(cwd))


def require_tool(name: str) -> None:
    """Skip the calling test when ``name`` is not installed (it is in the test extra)."""
    if run_tool(name, "--version").returncode != 0:
        pytest.skip(f"{name} is not installed: pip install -c constraints.txt -e '.[ros,test]'")
