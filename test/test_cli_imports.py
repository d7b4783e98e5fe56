"""`valvetrain-twin --help`, a sub-command's --help and the light commands (cam profiles, figures of the
cam) load neither numba nor the dynamics kernels (issue 12): the dynamics package loads its kernels on
first use. Each case runs the CLI in a fresh interpreter and reads its ``sys.modules`` afterwards."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("numba", "llvmlite", "valvetrain_twin.dynamics.integrator", "valvetrain_twin.dynamics.stepper",
         "valvetrain_twin.dynamics.batch", "rclpy", "matplotlib", "dask", "optuna")

PROBE = """
import contextlib, io, json, sys
from valvetrain_twin import cli
out = io.StringIO()
try:
    with contextlib.redirect_stdout(out):
        code = cli.main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "out": out.getvalue()[-2000:], "modules": sorted(sys.modules)}))
"""


def _modules_after(*argv: str) -> dict:
    p = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120,
                       cwd=str(REPO))
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"], ["sweep", "--help"], ["demo", "--help"],
                                  ["profile", "--law", "modified-trapezoidal", "--lift", "15", "--rise-angle", "90"]],
                         ids=["help", "simulate-help", "sweep-help", "demo-help", "profile"])
def test_light_commands_load_no_kernels(argv):
    r = _modules_after(*argv)
    assert r["code"] in (0, None), r["out"]
    assert r["out"].strip()                                         # it did print its help / profile
    loaded = [m for m in HEAVY if m in r["modules"]]
    assert not loaded, f"`valvetrain-twin {' '.join(argv)}` loaded {loaded}"


def test_the_kernels_load_on_first_use():
    """The probe sees the kernels: asking the dynamics package for the Stepper loads numba."""
    p = subprocess.run([sys.executable, "-c", "import sys, valvetrain_twin.dynamics as d; a = 'numba' in sys.modules; "
                        "d.Stepper; print(a, 'numba' in sys.modules, d.simulate.__module__)"],
                       capture_output=True, text=True, timeout=120, cwd=str(REPO))
    assert p.stdout.split() == ["False", "True", "valvetrain_twin.dynamics.batch"], p.stderr[-2000:]
