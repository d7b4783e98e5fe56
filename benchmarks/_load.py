"""CPU burners: ``VT_TEST_LOAD=N`` runs N busy processes beside the tests; bench_verdicts.py uses them too.

A bench PC is busy with other work; on a 2-core machine two burners are a fair stand-in (DESIGN.md).
Each burner is a separate Python process spinning in a loop at normal priority; they are started
once per pytest session and killed at its end (and die with their parent: they poll its pid).
"""

from __future__ import annotations

import os
import subprocess
import sys

_BURN = (
    "import os, sys, time\n"
    "parent = int(sys.argv[1])\n"
    "t = time.monotonic()\n"
    "while True:\n"
    "    for _ in range(200000):\n"
    "        pass\n"
    "    if time.monotonic() - t > 1.0:\n"
    "        t = time.monotonic()\n"
    "        try:\n"
    "            os.kill(parent, 0)\n"
    "        except OSError:\n"
    "            break\n"
)


def load_level(environ=None) -> int:
    """Number of burners asked for by ``VT_TEST_LOAD`` (0 when unset; a bad value is an error)."""
    raw = (environ if environ is not None else os.environ).get("VT_TEST_LOAD", "").strip()
    if not raw:
        return 0
    try:
        n = int(raw)
    except ValueError:
        raise SystemExit(f"VT_TEST_LOAD={raw!r}: give the number of CPU burners, e.g. VT_TEST_LOAD=2") from None
    if not 0 <= n <= 64:
        raise SystemExit(f"VT_TEST_LOAD={n}: must be 0..64 burners")
    return n


def start_burners(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", _BURN, str(os.getpid())], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(n)]


def stop_burners(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
