"""glibc malloc thresholds of a process (no ROS): where large temporary arrays and messages live.

glibc maps an allocation above its mmap threshold (128 KiB, raised dynamically up to 32 MiB after
frees) with ``mmap`` and unmaps it when freed, and gives the heap's free top back above its trim
threshold. A process that allocates and frees the same large buffers many times a second (a Dask
worker's per-design arrays; Fast DDS's DYNAMIC history, every published sample block) then pays page
faults for every one of them. ``mallopt`` fixes both thresholds (which also stops glibc's dynamic
adjustment). Users: :func:`valvetrain_twin.ros.common.tune_malloc` (every node at start) and
:func:`valvetrain_twin.studies.evaluate.tune_malloc` (every study worker).
"""

from __future__ import annotations

__all__ = ["set_malloc_thresholds"]

_M_TRIM_THRESHOLD = -1     # glibc malloc.h
_M_MMAP_THRESHOLD = -3


def set_malloc_thresholds(mmap_bytes: int, trim_bytes: int) -> bool:
    """``mallopt(M_MMAP_THRESHOLD, mmap_bytes)`` and ``mallopt(M_TRIM_THRESHOLD, trim_bytes)`` [bytes];
    True when both were set, False where there is no glibc ``mallopt`` (nothing changes)."""
    try:
        import ctypes
        import ctypes.util

        name = ctypes.util.find_library("c") or "libc.so.6"
        mallopt = ctypes.CDLL(name).mallopt
        mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    except (OSError, AttributeError, ValueError):
        return False
    return bool(mallopt(_M_TRIM_THRESHOLD, int(trim_bytes))) and bool(mallopt(_M_MMAP_THRESHOLD, int(mmap_bytes)))
