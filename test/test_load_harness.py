"""The VT_TEST_LOAD harness itself: burners really burn CPU and go away."""

from __future__ import annotations

import time

import pytest

import _load


def test_load_level_parses_and_refuses_bad_values():
    assert _load.load_level({}) == 0
    assert _load.load_level({"VT_TEST_LOAD": "2"}) == 2
    with pytest.raises(SystemExit, match="number of CPU burners"):
        _load.load_level({"VT_TEST_LOAD": "two"})
    with pytest.raises(SystemExit, match="0..64"):
        _load.load_level({"VT_TEST_LOAD": "-1"})


def test_a_burner_uses_cpu_and_stops():
    psutil = pytest.importorskip("psutil")
    procs = _load.start_burners(1)
    try:
        p = psutil.Process(procs[0].pid)
        p.cpu_percent(None)
        time.sleep(1.0)
        assert p.cpu_percent(None) > 20.0          # busy (a full core when the machine is idle)
    finally:
        _load.stop_burners(procs)
    assert procs[0].poll() is not None
