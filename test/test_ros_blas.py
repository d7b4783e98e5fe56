"""The nodes' package limits OpenBLAS to one thread before numpy loads (valvetrain_twin/ros/__init__.py),
unless the user set it."""

from __future__ import annotations

import os
import subprocess
import sys

_PROBE = ("import sys, valvetrain_twin.ros, numpy, os; "
          "assert 'numpy' in sys.modules; print(os.environ.get('OPENBLAS_NUM_THREADS'))")


def _probe(env_extra: dict) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    env.update(env_extra)
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout.strip()


def test_node_processes_get_one_openblas_thread_unless_the_user_chose():
    assert _probe({}) == "1"
    assert _probe({"OPENBLAS_NUM_THREADS": "2"}) == "2"
