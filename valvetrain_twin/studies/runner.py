"""Running a study: designs batched into tasks on Dask (``dask.distributed``), results into the store.

Executors: an embedded ``LocalCluster`` (processes, one thread each: the kernels are numba code that
holds the GIL), an existing cluster by its scheduler address (``tcp://HOST:8786``), or in-process
serial (no Dask). Each task evaluates ``batch_size`` consecutive designs (``auto``: about
:data:`TASK_TARGET_S` of work a task from the model's cost per design and speed, and at least
:data:`MIN_TASKS_PER_WORKER` tasks a worker: :func:`auto_batch_size`); the study's ``job`` (base
config and settings) is scattered to the workers once. The tasks are submitted before the store is
created, so the workers compute while the client writes it; finished batches are written by the client as
they arrive (:class:`valvetrain_twin.studies.store.BatchWriter`, the store's arrays opened once). A worker lost mid-task makes the
scheduler run its task elsewhere (``retries``); a batch that still fails is left not ``done`` and
reported, and ``--resume`` runs it again. The numba kernels load from their on-disk cache once per
worker process (``cache=True``), not per task; a worker's malloc is tuned once, on its first task
(:func:`valvetrain_twin.studies.evaluate.tune_malloc`).
"""

from __future__ import annotations

import contextlib
import time
import warnings
from pathlib import Path
from typing import Callable

from ..errors import InputError, SimulationError
from . import store
from .batching import (DESIGN_COST_S, MIN_TASKS_PER_WORKER, TASK_TARGET_S, auto_batch_size,  # noqa: F401
                       batch_size_for, design_cost_s, n_workers)
from .designs import generate
from .evaluate import run_batch


def batches(n: int, size: int) -> list[tuple[int, int]]:
    """[start, stop) design ranges of the batches (fixed by the batch size, so resume finds the same ones)."""
    return [(a, min(a + size, n)) for a in range(0, n, size)]


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A ``distributed.Client``: on ``scheduler`` when given, else on a new LocalCluster of ``workers`` processes."""
    import logging

    from distributed import Client

    from ..dynamics.batch import cpu_count

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler!r}: cannot connect ({exc})",
                             "start `dask scheduler` there, or leave --scheduler out for a local cluster") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or cpu_count()

    # the scheduler's HTTP server moves to a free port when another cluster holds 8787 (it says so as a warning)
    warnings.filterwarnings("ignore", message=r"Port \d+ is already in use", category=UserWarning)
    for name in ("distributed", "distributed.nanny", "distributed.scheduler", "distributed.worker"):
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = local_cluster(n)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


#: Dask's statistical profiler in every worker samples all thread stacks every 10 ms: measured here it
#: made a design's evaluation ~20-30 % dearer in CPU (a 1dof design 150-180 ms without it, 204-212 with
#: it, 154 in a plain process; benchmarks/bench_explore.py). The study's workers leave it off; for your
#: own `dask worker` processes set DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False (and the intervals
#: below as DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s and so on; docs/studies.md). The nanny's
#: MALLOC_TRIM_THRESHOLD_=65536 (Dask's default) is not set either: it tripled a design's page faults
#: (evaluate.tune_malloc, which the first task of any worker runs, undoes it where it is set).
#: The worker's event loop (its main thread; the task runs in another) took 3.0 % of the wall in CPU
#: with Dask's default intervals, and every wake-up takes the GIL from the running design: the
#: event-loop health tick every 20 ms (~1.1 % of the wall), the memory monitor every 100 ms (~0.8 %), the
#: system monitor every 500 ms. At 1 s / 1 s / 5 s it takes 1.3 % (a LocalCluster worker, 300 1dof
#: designs, /proc thread times; docs/benchmarks.md, Design studies). What they guard is slow to change in
#: a study (a design's memory is a few MB): memory limits are enforced within a second, not 0.1 s.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.admin.tick.interval": "1s",
                 "distributed.admin.tick.cycle": "5s",
                 "distributed.worker.memory.monitor-interval": "1s",
                 "distributed.admin.system-monitor.interval": "5s"}


def local_cluster(n: int):
    """A LocalCluster of ``n`` single-threaded worker processes for a study (:data:`WORKER_CONFIG`)."""
    import logging

    import dask
    from distributed import LocalCluster

    with dask.config.set(WORKER_CONFIG):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                            silence_logs=logging.ERROR)


def pending_batches(out: Path, st, designs: list[dict], resume: bool,
                    batch_size: int | None = None) -> tuple[list[tuple[int, int]], int]:
    """Create the store (or check it on resume); the batches still to run and the batch size used.

    A new store takes ``batch_size`` (default: the study's, ``auto`` as for one worker)."""
    n = len(designs)
    if resume and Path(out).exists():
        ds = store.open_store(out)
        fp = ds.attrs.get("study_fingerprint")
        if fp != st.fingerprint():
            raise InputError(f"--resume: the store {str(out)!r} holds another study (or the study or its base config "
                             "changed since)", "resume with the same study, or write a new --out")
        bs = int(ds.attrs["batch_size"])
        done = ds["done"].values
        return [(a, b) for a, b in batches(n, bs) if not done[a:b].all()], bs
    bs = int(batch_size or batch_size_for(st, n, 1))
    store.create_store(out, store.empty_dataset(st, designs), bs)
    return batches(n, bs), bs


def run_study(st, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              serial: bool = False, resume: bool = False, client=None,
              progress: Callable[[int, int], None] | None = None,
              on_batch: Callable[[int, int], None] | None = None) -> dict:
    """Run every design of ``st`` not yet in the store ``out``; returns counts and timings.

    ``serial`` evaluates in this process (no Dask); else on ``client`` when given, on ``scheduler``,
    or on a LocalCluster of ``workers``. ``progress(done, total)`` after each batch; ``on_batch(done_batches,
    total_batches)`` likewise (an exception from it stops the study, as an interrupt would).
    """
    out = Path(out)
    designs = generate(st)
    n = len(designs)
    existing = resume and out.exists()
    todo: list[tuple[int, int]] = []
    if existing:
        todo, bs = pending_batches(out, st, designs, True)
    elif out.exists():
        raise InputError(f"--out {str(out)!r} exists", "add --resume to continue that study, or remove it / choose "
                         "another path")
    if serial or (existing and not todo):
        ctx = contextlib.nullcontext(None)
    else:  # connect (or start the local cluster) before the store is created: a bad --scheduler leaves nothing
        ctx = contextlib.nullcontext(client) if client is not None else dask_client(scheduler, workers)
    with ctx as cl:
        job = st.job()
        paths = {f.name: f.path for f in st.factors}
        speeds = job["speeds_rpm"]
        futs: dict = {}
        t0 = time.perf_counter()
        if not existing:
            bs = batch_size_for(st, n, 1 if cl is None else n_workers(cl))
            todo = batches(n, bs)
        total = len(batches(n, bs))
        done0 = total - len(todo)
        failed: list[str] = []
        n_done = done0
        d_done = n - sum(b - a for a, b in todo)
        writer = None
        try:
            if todo and cl is not None:
                # submitted first: the workers compute while this process creates the store
                job_f = cl.scatter(job, broadcast=True)
                for a, b in todo:
                    f = cl.submit(run_batch, job_f, [(i, designs[i]) for i in range(a, b)], paths, pure=False,
                                  retries=2, key=f"design-batch-{a}-{b}-{st.fingerprint()[:8]}-{time.time_ns()}")
                    futs[f] = (a, b)
            if not existing:
                pending_batches(out, st, designs, False, bs)
            writer = store.BatchWriter(out, speeds)
            if progress:
                progress(d_done, n)

            def finished(results):
                nonlocal n_done, d_done
                writer.write(results)
                n_done += 1
                d_done += len(results)
                if progress:
                    progress(d_done, n)
                if on_batch:
                    on_batch(n_done, total)

            if todo and cl is None:
                for a, b in todo:
                    finished(run_batch(job, [(i, designs[i]) for i in range(a, b)], paths))
            elif todo:
                from distributed import as_completed

                for fut in as_completed(list(futs)):
                    a, b = futs[fut]
                    try:
                        res = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a task lost for good: report, resume reruns it
                        failed.append(f"designs {a}-{b - 1}: {type(exc).__name__}: {exc}")
                        continue
                    finished(res)
        finally:
            for fut in futs:
                fut.cancel()
            if writer is not None:
                writer.close()
    wall = time.perf_counter() - t0
    if failed:
        raise SimulationError(f"{len(failed)} of {total} batches failed ({failed[0][:200]})",
                              "the finished ones are in the store; run again with --resume to retry the rest")
    return {"designs": n, "batches": total, "batches_run": len(todo), "batches_before": done0, "wall_s": wall,
            "designs_run": sum(b - a for a, b in todo), "batch_size": bs}

