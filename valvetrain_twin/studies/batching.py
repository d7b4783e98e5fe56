"""Designs per Dask task (``batch_size: auto``): sized from the model's cost a design and the workers.

No imports of the package: :mod:`.runner` and :mod:`.optimize` both use it.
"""

from __future__ import annotations

import math

#: work a task should hold [s]: Dask's cost per task (scheduling, the result's transfer, the
#: client's store write, ~25 ms of client CPU for a batch's 40 arrays) stays below 1-3 % of it
TASK_TARGET_S = 1.5
#: tasks per worker at least: the last tasks end unevenly (half a task per worker is lost at the end
#: on average), and an interrupted study loses at most the batches in flight
MIN_TASKS_PER_WORKER = 8
#: CPU seconds of one design: fixed (loading the valvetrain, its lift area and harmonics) + per speed
#: (settling the cycle), the in-process loop of benchmarks/bench_explore.py on the 2-core development
#: machine, load 1-3 (1dof 10-12 ms + 0.74-0.97 ms x speeds, ohc 13-17 + 2.31-2.77, since the gas timing
#: evaluates the cam sparsely; it was 76-77 ms fixed; docs/benchmarks.md, Design studies); 2dof between
DESIGN_COST_S = {"1dof": (0.012, 0.0009), "2dof": (0.014, 0.0017), "ohc": (0.015, 0.0025)}


def design_cost_s(st) -> float:
    """Estimated CPU seconds of one design of ``st`` (:data:`DESIGN_COST_S`; the bisection of
    ``separation_resolution_rpm`` counted as 4 more speeds)."""
    a, b = DESIGN_COST_S.get(st.model, DESIGN_COST_S["ohc"])
    return a + b * (len(st.eval_speeds()) + (4 if st.separation_resolution_rpm else 0))


def auto_batch_size(st, n: int, workers: int) -> int:
    """Designs per task for ``batch_size: auto``: about :data:`TASK_TARGET_S` of work, but at least
    :data:`MIN_TASKS_PER_WORKER` tasks for each of ``workers``; 1 to 256."""
    by_cost = max(1, round(TASK_TARGET_S / design_cost_s(st)))
    by_tasks = max(1, math.ceil(n / (MIN_TASKS_PER_WORKER * max(1, int(workers)))))
    return max(1, min(by_cost, by_tasks, 256))


def batch_size_for(st, n: int, workers: int) -> int:
    """The study's ``batch_size``, or :func:`auto_batch_size` when it is ``auto`` (None)."""
    return int(st.batch_size) if st.batch_size else auto_batch_size(st, n, workers)


def n_workers(client) -> int:
    """Worker processes of a Dask client's cluster (1 when none has joined yet)."""
    try:
        return max(1, len(client.scheduler_info()["workers"]))
    except Exception:  # noqa: BLE001 - a count for sizing the batches only
        return 1
