"""Designs per second of a design study (issue 14 §4): in-process serial, the sweep's process pool, a
Dask LocalCluster of 1 and 2 worker processes and an external ``dask scheduler`` with 2 ``dask worker``
processes, in one run, by wall time and by CPU time.

    .venv/bin/python benchmarks/bench_explore.py [--designs 200] [--models 1dof ohc] [--batch-size auto]
                                                 [--step-rpm 50] [--repeats 1]

Modes: ``loop`` = :func:`valvetrain_twin.studies.evaluate.evaluate` per design in this process (no
store, no Dask: the in-process loop); ``serial`` = ``run_study(serial=True)`` (the loop plus the
Zarr writes); ``sweep pool`` = the pool ``sweep`` runs on (a forked ``multiprocessing`` pool of 2,
one design a task, no store); ``dask N`` = ``run_study(client=...)`` on a LocalCluster; ``dask
external`` = ``run_study`` through a ``dask scheduler`` and two ``dask worker`` processes started
beside (what ``explore --scheduler tcp://...`` uses). The study: a Latin hypercube of ``--designs`` designs of the shipped exhaust train (spring rate,
preload, lash, return law), speeds 1500-2700 rpm by ``--step-rpm`` plus rated and overspeed, each
design through :func:`valvetrain_twin.studies.run_study` into a new Zarr store (store writes
included, as ``explore`` does them). Serial = ``run_study(serial=True)`` in this process; Dask =
``run_study(client=...)`` on a LocalCluster (processes, 1 thread each) started and warmed up (each
worker has loaded the numba kernels) before the clock starts, so the figures are the steady cost
per design, not the cluster's start. The modes alternate per repeat; the medians are printed with:

- Dask's overhead per design: 1 - rate(1 worker) / rate(loop) (target <= 5 %; the client writes
  the store while the worker computes the next batch, so it can be negative);
- the scaling efficiency from 1 to 2 workers: rate(2) / (2 rate(1)) (target >= 85 %), beside the
  machine's own: ``2 plain processes`` (a ProcessPoolExecutor, each evaluating half the designs, no
  Dask, no store) against the loop, measured in the same run;
- per mode, the share of the wall time the workers spent inside evaluate() (the store's ``eval_s``
  summed over the designs, over workers x wall): what Dask's scheduling, transfers and the store
  writes leave of the workers' time, measured within one run and so less moved by other jobs.

- the CPU time of each mode (this process, which holds the client and a LocalCluster's scheduler,
  plus every process it started: workers, nannies, the pool, the external scheduler) per design
  against the loop's: Dask's overhead per design in CPU, which other jobs on a shared machine move
  far less than the wall time.

Every process evaluates with the same malloc settings: the warm-up study at the start runs
``run_batch`` here, which calls ``evaluate.tune_malloc`` (as each Dask worker's first task does), and the
pools are forked from this process after it.

Last, how the cost grows: the in-process loop at 100 and 25 rpm steps gives the cost per design
(CPU time) as a fixed part (loading the valvetrain, the cam's lift area and harmonics) plus a part per speed;
a study costs designs x that, divided over the workers.

``--profile N``: instead, where one design's CPU goes: ``N`` designs of each model in this process
under cProfile, the cumulative time of the evaluation's phases (:data:`PHASES`: the overrides,
``load_valvetrain`` and of it the exhaust-gas timing ``evo_delay``, the speeds' ``simulate``, the
per-speed summaries, the derived quantities, the harmonic orders) per design, and the rest of ``_run``
(the responses, the lift area). cProfile's own overhead inflates every phase by roughly a tenth; the
shares are what it is for.

``--probe N``: instead, Dask's cost on the worker itself: a LocalCluster of 1 worker runs ``N``
designs as ``run_batch`` tasks of 10 (no store), alternating with the in-process loop ``--repeats``
times; per design the worker process's CPU (psutil) and the wall against the loop's, and this
process's CPU (Dask's client and scheduler) meanwhile.

Wall time on a shared 2-core machine: other jobs take cores from the 2-worker run first, so its
figure is a lower bound of what two free cores give.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from valvetrain_twin.studies import generate, parse_study, run_study  # noqa: E402
from valvetrain_twin.studies.evaluate import evaluate  # noqa: E402
from valvetrain_twin.studies.runner import local_cluster  # noqa: E402


def make_study(n: int, model: str, batch: int, step: float, seed: int = 1):
    return parse_study({
        "study": f"bench_{model}", "config": str(REPO / "config" / "dmu_engine.yaml"), "valve": "exhaust",
        "model": model, "speeds": {"from_rpm": 1500, "to_rpm": 2700, "step_rpm": step}, "batch_size": batch,
        "design": {"type": "latin-hypercube", "samples": n, "seed": seed, "include_base": False},
        "factors": {
            "rate": {"path": "valvetrains.exhaust.springs.0.rate_n_per_mm", "range": [25.0, 33.0]},
            "preload": {"path": "valvetrains.exhaust.springs.0.preload_n", "range": [480.0, 620.0]},
            "lash": {"path": "events.exhaust.lash_mm", "range": [0.6, 0.75]},
            "law": {"path": "events.exhaust.return.law", "levels": ["modified-sine", "cycloidal", "poly-345"]},
        }})


#: the phases of one design's evaluation reported by ``--profile``: label -> (file suffix, function name);
#: a label indented by two spaces is part of an earlier phase
PHASES = {
    "apply_overrides": ("valvetrain_twin/config.py", "apply_overrides"),
    "load_valvetrain": ("valvetrain_twin/dynamics/params.py", "load_valvetrain"),
    "  of it evo_delay (gas timing)": ("valvetrain_twin/dynamics/params.py", "evo_delay"),
    "simulate (the speeds)": ("valvetrain_twin/dynamics/batch.py", "simulate"),
    "  of it derived_quantities (once a design)": ("valvetrain_twin/dynamics/derived.py", "_derived"),
    "per-speed summaries": ("valvetrain_twin/dynamics/batch.py", "summary"),
    "harmonic_orders": ("valvetrain_twin/dynamics/batch.py", "harmonic_orders"),
}


def design_profile(model: str, n: int = 10, step: float = 50.0) -> dict[str, float]:
    """CPU ms per design of each of :data:`PHASES` (cProfile's cumulative time) over ``n`` designs of the
    bench study, after two warm-up designs; also ``total`` (``evaluate``) and ``rest of _run``."""
    import cProfile
    import pstats

    from valvetrain_twin.studies.evaluate import tune_malloc

    st = make_study(n + 2, model, 10, step)
    job, paths = st.job(), {f.name: f.path for f in st.factors}
    designs = generate(st)
    tune_malloc()
    for d in designs[:2]:
        evaluate(job, d, paths)
    prof = cProfile.Profile()
    prof.enable()
    for d in designs[2:]:
        evaluate(job, d, paths)
    prof.disable()
    stats = pstats.Stats(prof).stats  # {(file, line, name): (cc, nc, tottime, cumtime, callers)}

    def cum(fname: str, func: str) -> float:
        return 1e3 * sum(v[3] for k, v in stats.items() if k[0].endswith(fname) and k[2] == func) / n

    out = {label: cum(*key) for label, key in PHASES.items()}
    out["total"] = cum("valvetrain_twin/studies/evaluate.py", "evaluate")
    run = cum("valvetrain_twin/studies/evaluate.py", "_run")
    out["rest of _run (responses, lift area)"] = run - sum(v for k, v in out.items()
                                                           if k not in ("total", "apply_overrides")
                                                           and not k.startswith(" "))
    return out


def worker_probe(model: str, n: int = 100, repeats: int = 3, step: float = 50.0) -> list[dict]:
    """Per repeat, ms a design: the loop's CPU and wall in this process, then the same designs on a
    LocalCluster of 1 worker (``run_batch`` tasks of 10, no store): the worker process's CPU, the
    wall, and this process's CPU meanwhile (Dask's client and scheduler)."""
    import psutil
    from distributed import Client

    from valvetrain_twin.studies.evaluate import run_batch, tune_malloc

    st = make_study(n, model, 10, step)
    job, paths = st.job(), {f.name: f.path for f in st.factors}
    designs = generate(st)
    tune_malloc()
    warm(model)
    me = psutil.Process()

    def cpu(p) -> float:
        t = p.cpu_times()
        return t.user + t.system

    out = []
    cl = local_cluster(1)
    client = Client(cl)
    try:
        client.run(warm, model)
        wproc = psutil.Process(next(iter(client.run(os.getpid).values())))
        job_f = client.scatter(job, broadcast=True)
        for _ in range(repeats):
            c0, t0 = cpu(me), time.perf_counter()
            for d in designs:
                evaluate(job, d, paths)
            row = {"loop_cpu_ms": 1e3 * (cpu(me) - c0) / n, "loop_wall_ms": 1e3 * (time.perf_counter() - t0) / n}
            w0, c0, t0 = cpu(wproc), cpu(me), time.perf_counter()
            futs = [client.submit(run_batch, job_f, [(i, designs[i]) for i in range(a, min(a + 10, n))], paths,
                                  pure=False) for a in range(0, n, 10)]
            done = sum(len(f.result()) for f in futs)
            assert done == n
            row.update(worker_cpu_ms=1e3 * (cpu(wproc) - w0) / n, worker_wall_ms=1e3 * (time.perf_counter() - t0) / n,
                       client_cpu_ms=1e3 * (cpu(me) - c0) / n, load=os.getloadavg()[0])
            out.append(row)
    finally:
        client.close()
        cl.close()
    return out


def warm(model: str) -> float:
    """Load the kernels of ``model`` in this process (a worker's first task would do it)."""
    st = make_study(2, model, 2, 600.0)
    t = time.perf_counter()
    evaluate(st.job(), {"rate": 29.0, "preload": 550.0, "lash": 0.69, "law": "cycloidal"},
             {f.name: f.path for f in st.factors})
    return time.perf_counter() - t


def _eval_part(model: str, n: int, batch: int, step: float, part: int, parts: int) -> float:
    """Evaluate every ``parts``-th design of the study from ``part`` (a plain worker process, no Dask)."""
    st = make_study(n, model, batch, step)
    paths = {f.name: f.path for f in st.factors}
    for d in generate(st)[part::parts]:
        evaluate(st.job(), d, paths)
    return time.perf_counter()


def _cpu_of(pids) -> float:
    """CPU seconds (user + system) of this process and of the processes ``pids`` (a mode's workers,
    nannies, pool or scheduler; gone ones count 0)."""
    import psutil

    total = 0.0
    for pid in (os.getpid(), *pids):
        try:
            c = psutil.Process(pid).cpu_times()
            total += c.user + c.system
        except psutil.Error:
            pass
    return total


def _dask_pids(client) -> list[int]:
    """The workers' and their nannies' process ids of a Dask client's cluster."""
    import psutil

    pids = set(client.run(os.getpid).values())
    for pid in list(pids):
        try:
            par = psutil.Process(pid).parent()
            if par is not None and par.pid != os.getpid():
                pids.add(par.pid)
        except psutil.Error:
            pass
    return sorted(pids)


def _pool_eval(args) -> None:
    model, n, batch, step, i = args
    st = _POOL_STUDY.get((model, n, batch, step))
    if st is None:
        st = _POOL_STUDY[(model, n, batch, step)] = make_study(n, model, batch, step)
    evaluate(st.job(), generate(st)[i], {f.name: f.path for f in st.factors})


_POOL_STUDY: dict = {}


def _external_cluster(workers: int = 2):
    """A ``dask scheduler`` and ``workers`` ``dask worker`` processes on localhost (their logs in a temp
    folder); returns (processes, address)."""
    import socket
    import subprocess

    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        port = so.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    exe = Path(sys.executable).parent / "dask"
    cli = [str(exe)] if exe.exists() else [shutil.which("dask") or "dask"]
    logdir = Path(tempfile.mkdtemp(prefix="bench_explore_dask_"))
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False",   # as the study's own workers
               DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL="1s", DASK_DISTRIBUTED__ADMIN__TICK__CYCLE="5s",
               DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL="1s",
               DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL="5s")
    procs = [subprocess.Popen(cli + ["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=open(logdir / "scheduler.log", "w"), stderr=subprocess.STDOUT, env=env)]
    for k in range(workers):
        procs.append(subprocess.Popen(cli + ["worker", addr, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
                                             "--no-dashboard", "--name", f"w{k}"],
                                      stdout=open(logdir / f"worker{k}.log", "w"), stderr=subprocess.STDOUT, env=env))
    procs[0].logdir = logdir     # removed when the mode's cluster is closed
    return procs, addr


def _open_cluster(mode: str, model: str):
    """The cluster of a Dask mode, its workers warmed up (kernels loaded): (client, close(), pids)."""
    from distributed import Client

    if mode == "dask external":
        procs, addr = _external_cluster(2)
        client = Client(addr, timeout="60s")
        client.wait_for_workers(2, timeout=60)
        pids = [p.pid for p in procs]

        def close():
            import subprocess

            client.close()
            for p in procs[::-1]:          # the workers first: without their scheduler they retry for a while
                p.terminate()
            for p in procs[::-1]:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
            shutil.rmtree(procs[0].logdir, ignore_errors=True)
    else:
        cl = local_cluster(1 if "1" in mode else 2)     # as run_study makes it (WORKER_CONFIG)
        client = Client(cl)
        pids = _dask_pids(client)

        def close():
            client.close()
            cl.close()
    client.run(warm, model)
    return client, close, pids


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=200)
    ap.add_argument("--models", nargs="+", default=["1dof", "ohc"])
    ap.add_argument("--batch-size", type=lambda v: v if v == "auto" else int(v), default="auto",
                    help="designs per task, or auto (runner.auto_batch_size; default)")
    ap.add_argument("--step-rpm", type=float, default=50.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--cost-designs", type=int, default=30, help="designs of the cost-growth runs")
    ap.add_argument("--cost-only", action="store_true", help="only the cost-growth runs (no Dask)")
    ap.add_argument("--no-external", action="store_true", help="skip the external dask scheduler mode")
    ap.add_argument("--profile", type=int, metavar="N", default=0,
                    help="only: where one design's CPU goes (cProfile over N designs of each model)")
    ap.add_argument("--probe", type=int, metavar="N", default=0,
                    help="only: Dask's cost on the worker (N designs, 1 worker, no store, vs the loop, --repeats times)")
    args = ap.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)
    if args.probe:
        for model in args.models:
            print(f"# {model}: {args.probe} designs, LocalCluster of 1 worker (run_batch tasks of 10, no store) "
                  f"alternating with the loop; ms a design")
            for r in worker_probe(model, args.probe, args.repeats, args.step_rpm):
                print(f"{model:5s} loop CPU {r['loop_cpu_ms']:6.1f} wall {r['loop_wall_ms']:6.1f} | worker CPU "
                      f"{r['worker_cpu_ms']:6.1f} ({100 * (r['worker_cpu_ms'] / r['loop_cpu_ms'] - 1):+.1f} %) wall "
                      f"{r['worker_wall_ms']:6.1f} ({100 * (r['worker_wall_ms'] / r['loop_wall_ms'] - 1):+.1f} %) | "
                      f"client CPU {r['client_cpu_ms']:5.2f} | load {r['load']:.1f}")
        return 0
    if args.profile:
        for model in args.models:
            prof = design_profile(model, args.profile, args.step_rpm)
            print(f"# {model}: CPU ms per design under cProfile, {args.profile} designs, step {args.step_rpm:g} rpm")
            for label, ms in prof.items():
                print(f"{model:5s} {label:46s} {ms:7.1f} ms  {100 * ms / prof['total']:5.1f} %")
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="bench_explore_"))
    print(f"# bench_explore: {args.designs} designs (LHS), batch {args.batch_size}, speeds 1500-2700 rpm step "
          f"{args.step_rpm:g} + rated/overspeed; {os.cpu_count()} cpus; load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    # imports and the first store of the process (xarray's and zarr's), outside the clock
    run_study(make_study(2, "1dof", 2, 600.0), tmp / "warm.zarr", serial=True)
    try:
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(2)
        import multiprocessing as mp

        sweep_pool = mp.get_context("fork").Pool(2) if "fork" in mp.get_all_start_methods() else None
        rows = []
        for model in ([] if args.cost_only else args.models):
            st = make_study(args.designs, model, args.batch_size, args.step_rpm)
            n_speeds = len(st.eval_speeds())
            warm(model)
            list(pool.map(warm, [model, model]))
            if sweep_pool is not None:
                sweep_pool.map(warm, [model, model], chunksize=1)
            designs = generate(st)
            paths = {f.name: f.path for f in st.factors}
            times: dict[str, list[float]] = {"loop": [], "serial": [], "dask 1 worker": [], "dask 2 workers": [],
                                             "2 plain processes": []}
            if sweep_pool is not None:
                times["sweep pool"] = []
            if not args.no_external:
                times["dask external"] = []
            cpu: dict[str, list[float]] = {m: [] for m in times}
            # the processes each mode runs on (besides this one, which holds the loop, the client and a
            # LocalCluster's scheduler and nannies); a Dask mode's cluster exists only during its run
            # (started and warmed up before the clock), so no idle cluster's CPU is counted in another mode
            mode_pids = {"loop": [], "serial": [], "2 plain processes": [p.pid for p in pool._processes.values()]}
            if sweep_pool is not None:
                mode_pids["sweep pool"] = [p.pid for p in sweep_pool._pool]
            busy: dict[str, list[float]] = {m: [] for m in times}
            bsz: dict[str, int] = {}
            for r in range(args.repeats):
                for mode in times:
                    out = tmp / f"{model}_{mode.replace(' ', '_')}_{r}.zarr"
                    if mode.startswith("dask"):
                        client, close, mode_pids[mode] = _open_cluster(mode, model)
                    t0, c0 = time.perf_counter(), _cpu_of(mode_pids[mode])
                    if mode == "loop":
                        for d in designs:
                            evaluate(st.job(), d, paths)
                    elif mode == "serial":
                        bsz[mode] = run_study(st, out, serial=True)["batch_size"]
                    elif mode == "2 plain processes":   # the machine's own 1 -> 2 ceiling: no Dask, no store
                        list(pool.map(_eval_part, *zip(*[(model, args.designs, args.batch_size, args.step_rpm, i, 2)
                                                         for i in range(2)])))
                    elif mode == "sweep pool":      # sweep's pool: forked, one design a task, no store
                        sweep_pool.map(_pool_eval, [(model, args.designs, args.batch_size, args.step_rpm, i)
                                                    for i in range(len(designs))], chunksize=1)
                    else:
                        bsz[mode] = run_study(st, out, client=client)["batch_size"]
                    times[mode].append(time.perf_counter() - t0)
                    cpu[mode].append(_cpu_of(mode_pids[mode]) - c0)
                    if mode.startswith("dask"):
                        close()
                    if mode not in ("loop", "2 plain processes", "sweep pool"):  # the workers' own time in evaluate() (eval_s)
                        from valvetrain_twin.studies import open_store

                        busy[mode].append(float(open_store(out)["eval_s"].sum()))
                    shutil.rmtree(out, ignore_errors=True)
            med = {m: statistics.median(v) for m, v in times.items()}
            rate = {m: args.designs / t for m, t in med.items()}
            over = 1.0 - rate["dask 1 worker"] / rate["loop"]
            over_store = 1.0 - rate["dask 1 worker"] / rate["serial"]
            eff = rate["dask 2 workers"] / (2.0 * rate["dask 1 worker"])
            ceil = rate["2 plain processes"] / (2.0 * rate["loop"])
            cmed = {m: statistics.median(v) for m, v in cpu.items()}
            for m in times:
                util = ""
                if busy[m]:
                    k = 2 if ("2" in m or "external" in m) else 1
                    util = (f"; batches of {bsz[m]}; workers busy in evaluate() "
                            f"{100 * statistics.median(busy[m]) / (k * med[m]):.0f} % of the wall")
                print(f"{model:5s} {m:17s} {med[m]:7.2f} s  {rate[m]:7.2f} designs/s  "
                      f"({1e3 * med[m] / args.designs / n_speeds:.2f} ms per design-speed; CPU "
                      f"{1e3 * cmed[m] / args.designs:.1f} ms a design, {100 * (cmed[m] / cmed['loop'] - 1):+.1f} % "
                      f"vs the loop{util})")
            print(f"{model:5s} Dask overhead per design (1 worker vs the loop): {100 * over:+.1f} % (target <= 5 %); "
                  f"vs the serial study with its store writes: {100 * over_store:+.1f} %; "
                  f"scaling 1 -> 2 workers: {100 * eff:.0f} % (target >= 85 %)")
            if args.repeats > 1:    # each repeat's own pair (its modes ran one after another): the spread
                rep_over = [100 * (1.0 - a / b) for a, b in zip(times["loop"], times["dask 1 worker"])]
                rep_eff = [100 * a / (2.0 * b) for a, b in zip(times["dask 1 worker"], times["dask 2 workers"])]
                print(f"{model:5s} per repeat: overhead " + " / ".join(f"{v:+.1f}" for v in rep_over)
                      + " %; scaling " + " / ".join(f"{v:.0f}" for v in rep_eff) + " %")
            print(f"{model:5s} the machine's own scaling, 2 plain processes vs the loop (same run): {100 * ceil:.0f} %; "
                  f"Dask's 2 workers reach {100 * rate['dask 2 workers'] / rate['2 plain processes']:.0f} % of them")
            cpu_over = {m: cmed[m] / cmed["loop"] - 1.0 for m in cmed if m.startswith("dask")}
            print(f"{model:5s} Dask overhead per design in CPU time (every process of the mode vs the loop): "
                  + ", ".join(f"{m[5:]} {100 * v:+.1f} %" for m, v in cpu_over.items()) + " (target <= 5 %)")
            if "dask external" in rate:
                print(f"{model:5s} external scheduler + 2 workers: {rate['dask external']:.2f} designs/s, "
                      f"{100 * rate['dask external'] / rate['dask 2 workers']:.0f} % of the LocalCluster's 2 workers")
            rows.append((model, rate, over, eff))
        # how the cost grows: the in-process loop at two speed steps gives a + b x speeds per design
        for model in args.models:
            warm(model)
            pts = []
            for step in (100.0, 25.0):
                st = make_study(args.cost_designs, model, args.batch_size, step, seed=2)
                designs, paths = generate(st), {f.name: f.path for f in st.factors}
                t0 = time.process_time()   # CPU time: what the other jobs on a shared machine change least
                for d in designs:
                    evaluate(st.job(), d, paths)
                pts.append((len(st.eval_speeds()), (time.process_time() - t0) / len(designs)))
            (n1, t1), (n2, t2) = pts
            b = (t2 - t1) / (n2 - n1)
            a = t1 - b * n1
            print(f"{model:5s} CPU per design (loop, {args.cost_designs} designs at {n1} and {n2} speeds): "
                  f"{1e3 * a:.0f} ms + {1e3 * b:.2f} ms x speeds")
        print(f"# load average after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    finally:
        if "pool" in locals():
            pool.shutdown()
        if locals().get("sweep_pool") is not None:
            sweep_pool.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
