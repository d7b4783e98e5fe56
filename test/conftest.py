"""Shared pytest fixtures.

ROS tests run over real DDS between real processes, isolated: discovery limited to localhost and a
random per-session ROS_DOMAIN_ID, so that parallel runs on one machine do not see each other.
"""

from __future__ import annotations

import importlib.util
import os
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

HAVE_RCLPY = importlib.util.find_spec("rclpy") is not None

import _load  # noqa: E402  (test/ is on sys.path under pytest)

_BURNERS: list = []


def pytest_configure(config):
    """VT_TEST_LOAD=N: N CPU burners run beside the whole session (a busy bench PC; see _load.py)."""
    n = _load.load_level()
    if n and not _BURNERS:
        _BURNERS.extend(_load.start_burners(n))


def pytest_unconfigure(config):
    _load.stop_burners(_BURNERS)
    _BURNERS.clear()


def pytest_report_header(config):
    n = len(_BURNERS)
    return f"VT_TEST_LOAD: {n} CPU burner(s) running" if n else "VT_TEST_LOAD: no CPU burners (set VT_TEST_LOAD=2)"


def pytest_collection_modifyitems(config, items):
    if HAVE_RCLPY:
        return
    skip = pytest.mark.skip(reason="rclpy not importable (install the [ros] extra)")
    for item in items:
        if "ros" in item.keywords:
            item.add_marker(skip)


def _fresh_domain_id() -> int:
    return random.SystemRandom().randint(1, 100)


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for child processes (and this one) on a fresh, localhost-only DDS domain."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_fresh_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(k, env[k])
    return env


@pytest.fixture
def repo() -> Path:
    return REPO
