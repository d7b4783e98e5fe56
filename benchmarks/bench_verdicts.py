"""Verdicts under load (issue 10): the twin's verdicts must not depend on how busy the machine is.

    .venv/bin/python benchmarks/bench_verdicts.py [--runs 10] [--duration 40] [--no-idle] [--no-load]
                                                  [--quick] [--no-faults] [--no-soak] [--out DIR]
                                                  [--analyze-only]

Each condition, **idle** (nothing started by this script) and **2 burners** (two busy-loop processes,
started and killed by this script: on the 2-core machine both cores are taken), runs:

1. ``--runs`` default demo runs (``valvetrain-twin demo --out DIR``: profile overspeed, ``--duration``
   s). Per run: the demo's exit code (and the nodes'); the **float onset** (lowest engine speed of a
   live float event, and the speed of the first float in time) against the model's **dynamic
   separation speed** (``valvetrain-twin float-speed`` with the model, spacing, valve and config of the
   run's first recorded ``valvetrain/derived`` message), target ±2 %; the live float events below
   0.98 × that speed (target 0); the live events against the **same model run offline, continuously**,
   on the crank trace recorded in the bag (``/crank_angle`` sorted by stamp, each reading fed to
   ``LiveSim(Stepper(...))``, the blocks to a ``StreamMonitor`` with the run's recorded
   ``valvetrain/monitor_params``): float and bounce events matched one to one (same kind, cam-angle
   spans overlapping within one spacing), live → offline and offline → live (target: all); the demo's
   own "offline analysis found X/Y live events" (the monitor re-run on the recorded samples); the
   bag's completeness (crank messages published / recorded, samples and blocks published by sim_node
   / recorded, events received by the demo / recorded; the summary's published/recorded/missing
   fields where the demo writes them, else 'n/a'), crank stamp gaps > 5 ms in the bag, and sim_node's
   diagnostics (restarts, late spans, longest late span, crank readings it got).
2. One demo run of ``--profile faults`` (noise, jitter, 1 % drops, a stall, a jump back, NaNs), in
   the loaded condition (the idle one with ``--no-load``): no float below 0.98 × the separation speed;
   restarts counted by reason from sim_node's ``{"kind": "restart"}`` events.
3. The soak short form of test/test_soak.py (``benchmarks/bench_soak.run_soak``: 3 reference cycles
   unloaded, then 16 cycles of 30 s engine time at time scale 50, with the recorder) with the soak
   part under the burners: verdicts unchanged against the unloaded reference; its summary is printed.

The children (demo, nodes, float-speed) run the code of the tree this script lives in (it is put
first on PYTHONPATH): run the copy in an exported tree (``git archive HEAD | tar -x -C DIR`` and the
commit id in ``DIR/.commit``) to measure one commit while others edit the work tree. ``--analyze-only
--out DIR`` re-analyses the runs of an earlier call.

Every run gets a DDS domain probed to be empty first (another session's test on the same domain once
re-parameterised a benchmark's sim_node in the middle of a run); a run whose bag shows a change of
sim_node's model/spacing or of the monitor's settings is reported as *disturbed*. The figures of each
condition are printed side by side, with the machine, load average, date and commit; the script exits
1 if any target is missed (after printing everything), 2 if a run could not be made at all.
Timing-dependent figures (gaps, late spans) depend on the machine and on what else runs on it.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks._load import start_burners  # noqa: E402

ONSET_TOL = 0.02          # float onset within ±2 % of the dynamic separation speed
BELOW = 0.98              # no float below 0.98 x the dynamic separation speed
GAP_S = 0.005             # crank stamp gaps counted above this [s]
MATCH_KINDS = ("float", "bounce")

# ----------------------------------------------------------------------------------- machinery

class Burners:
    """``n`` CPU burners (busy loops at normal priority) while the ``with`` block runs; CPU they got."""

    def __init__(self, n: int):
        self.n = n
        self.procs: list[subprocess.Popen] = []
        self.t0 = 0.0
        self.cpu_pct: list[float] = []

    def __enter__(self):
        self.procs = start_burners(self.n)
        self.t0 = time.monotonic()
        return self

    def cpu(self) -> list[float]:
        """% of one core each burner got since it started."""
        try:
            import psutil
        except ImportError:
            return []
        out = []
        wall = max(time.monotonic() - self.t0, 1e-9)
        for p in self.procs:
            try:
                ct = psutil.Process(p.pid).cpu_times()
                out.append(100.0 * (ct.user + ct.system) / wall)
            except psutil.Error:
                out.append(math.nan)
        return out

    def __exit__(self, *exc):
        self.cpu_pct = self.cpu()
        for p in self.procs:
            p.kill()
        for p in self.procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
        self.procs = []
        return False


def free_domain(avoid: set[int] | None = None, listen_s: float = 1.5, tries: int = 12) -> tuple[int, str]:
    """A ROS domain id (1..101) on which no other node is seen on localhost for ``listen_s``.

    101 first (the random choice of the demo and of the tests is 1..100), then random ones. Returns
    (domain, note); the note says when no empty domain was found (the last probed is used)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    import rclpy
    from rclpy.context import Context

    cands = [101] + random.SystemRandom().sample(range(1, 101), 100)
    cands = [d for d in cands if d not in (avoid or set())][:tries]
    seen = ""
    for d in cands:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=d)
        node = rclpy.create_node(f"bench_verdicts_probe_{os.getpid()}", context=ctx)
        try:
            end = time.monotonic() + listen_s
            others = []
            while time.monotonic() < end:
                time.sleep(0.1)
                others = [n for n, _ns in node.get_node_names_and_namespaces()
                          if not n.startswith("bench_verdicts_probe")]
                if others:
                    break
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)
        if not others:
            return d, ""
        seen = f"domain {d} busy ({', '.join(sorted(set(others))[:4])})"
    return cands[-1], f"no empty domain found in {len(cands)} probes; last: {seen}"


def child_env(env: dict | None = None) -> dict:
    """Environment of the child processes: this tree first on PYTHONPATH, so that the demo and its
    nodes run the code of the tree this script lives in (the same as the venv's editable install for
    /work/main; an exported tree of one commit otherwise)."""
    env = dict(os.environ if env is None else env)
    pp = [str(REPO)] + [x for x in env.get("PYTHONPATH", "").split(os.pathsep) if x and x != str(REPO)]
    env["PYTHONPATH"] = os.pathsep.join(pp)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def warm_up_kernels(model: str = "ohc") -> str:
    """Compile or load the dynamics kernels of this tree once before the first run (a fresh tree
    compiles for 15-45 s; the demo would do it too, before its nodes start)."""
    code = ("import json; from valvetrain_twin.dynamics.warmup import warm_up; "
            f"r = warm_up(models=({model!r},)); "
            "print(json.dumps({k: r[k] for k in ('seconds', 'compiled', 'loaded')}, default=str))")
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900, env=child_env(),
                             cwd=str(REPO))
        return (out.stdout.strip().splitlines() or [out.stderr.strip()[-300:]])[-1]
    except (OSError, subprocess.SubprocessError) as exc:
        return f"warm-up failed: {exc}"


def twin_exe() -> list[str]:
    exe = Path(sys.executable).parent / "valvetrain-twin"
    if exe.exists():
        return [str(exe)]
    w = shutil.which("valvetrain-twin")
    return [w] if w else [sys.executable, "-m", "valvetrain_twin.cli"]


def loadavg() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def machine_line() -> str:
    model = ""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    rev = "?"
    if (REPO / ".git").exists():
        try:
            rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                                 text=True, timeout=10).stdout.strip() or "?"
            dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            n = len(dirty.splitlines())
            rev += f" + uncommitted changes in {n} tracked file(s) of the work tree" if n else " (clean)"
        except (OSError, subprocess.SubprocessError):
            pass
    elif (REPO / ".commit").exists():     # a tree exported with `git archive` (+ the commit id written beside it)
        rev = (REPO / ".commit").read_text().strip() + f" (exported tree {REPO})"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"machine: {os.uname().nodename}, {cores} cores ({model or '?'}); "
            f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC; commit {rev}; Python {sys.version.split()[0]}")


# ----------------------------------------------------------------------------------- one demo run

@dataclass
class Run:
    condition: str
    label: str
    profile: str
    dir: Path
    rc: int | None = None
    wall_s: float = math.nan
    domain: int = -1
    domain_note: str = ""
    load_before: str = ""
    fig: dict = field(default_factory=dict)


def run_demo(run: Run, duration: float, printer=print) -> None:
    run.domain, run.domain_note = free_domain()
    run.load_before = loadavg()
    if run.dir.exists():
        shutil.rmtree(run.dir)
    run.dir.parent.mkdir(parents=True, exist_ok=True)
    argv = twin_exe() + ["demo", "--out", str(run.dir), "--profile", run.profile, "--duration", f"{duration:g}",
                         "--domain-id", str(run.domain)]
    log = run.dir.parent / f"{run.dir.name}.log"
    env = child_env()
    t0 = time.monotonic()
    with open(log, "wb") as fh:
        p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=str(REPO))
        try:
            run.rc = p.wait(timeout=4 * duration + 300)
        except subprocess.TimeoutExpired:
            p.send_signal(2)
            try:
                run.rc = p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                run.rc = p.wait(10)
            run.domain_note += " (timed out)"
    run.wall_s = time.monotonic() - t0
    (run.dir.parent / f"{run.dir.name}.run.json").write_text(json.dumps(
        {"rc": run.rc, "wall_s": run.wall_s, "domain": run.domain, "domain_note": run.domain_note,
         "load_before": run.load_before, "condition": run.condition, "profile": run.profile}))
    printer(f"  {run.condition:9s} {run.label:8s} exit {run.rc}, {run.wall_s:.0f} s wall, domain {run.domain}"
            f"{' (' + run.domain_note + ')' if run.domain_note else ''}, load before {run.load_before}")


# ----------------------------------------------------------------------------------- analysis

_SEP_CACHE: dict = {}


def separation_speed(derived: dict) -> tuple[float | None, str]:
    """The model's dynamic separation speed [rpm] for the run's valve, model, spacing and config
    (``valvetrain-twin float-speed --json``), cached."""
    key = (derived.get("config_file"), tuple(derived.get("overrides") or ()), derived.get("valve"),
           derived.get("model"), float(derived.get("spacing_deg")))
    if key in _SEP_CACHE:
        return _SEP_CACHE[key]
    cfg, ov, valve, model, sp = key
    argv = twin_exe() + ["float-speed", "--model", str(model), "--spacing-deg", f"{sp:g}", "--json"]
    if valve:
        argv += ["--valve", str(valve)]
    if cfg:
        argv += ["--config", str(cfg)]
    for o in ov:
        argv += ["--set", str(o)]
    note = f"float-speed --model {model} --spacing-deg {sp:g} --valve {valve}"
    if derived.get("typed_overrides"):
        note += f" (NOT applied: sim_node typed overrides {derived['typed_overrides']})"
    try:
        out = subprocess.run(argv, capture_output=True, text=True, timeout=600, env=child_env(), cwd=str(REPO))
        v = json.loads(out.stdout).get("dynamic_separation_speed_rpm")
    except (subprocess.SubprocessError, ValueError, OSError) as exc:
        v, note = None, f"{note}: failed ({exc})"
    _SEP_CACHE[key] = (None if v is None else float(v), note)
    return _SEP_CACHE[key]


def _read_small_topics(bag: Path) -> tuple[list[dict], list[dict], list[dict]]:
    """Every ``valvetrain/derived`` and ``valvetrain/monitor_params`` message (in recorded order) and
    the key-values of each ``sim_node: dynamics`` / ``sim_node: crank input`` status."""
    from valvetrain_twin.record.bag import BagReader

    r = BagReader(bag)
    derived, mparams, diags = [], [], []
    names = [n for n in r.topics if n.endswith(("valvetrain/derived", "valvetrain/monitor_params", "diagnostics"))]
    for topic, _typ, ts, msg in r.messages(names):
        if topic.endswith("diagnostics"):
            for st in msg.status:
                if st.name.startswith("sim_node"):
                    diags.append({"t": ts * 1e-9, "name": st.name, **{kv.key: kv.value for kv in st.values}})
            continue
        try:
            d = json.loads(msg.data)
        except ValueError:
            continue
        (derived if topic.endswith("derived") else mparams).append(d)
    r.close()
    return derived, mparams, diags


def _valvetrain(derived: dict):
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import load_valvetrain

    data, _ = load_config(derived.get("config_file") or None, list(derived.get("overrides") or []))
    typed = derived.get("typed_overrides") or {}
    if typed:
        from valvetrain_twin import vt_params

        data = vt_params.with_values(data, typed)
    return load_valvetrain(data, valve=derived.get("valve") or "exhaust")


def offline_replay(crank: np.ndarray, derived: dict, setup: dict, drop_frac: float = 0.0,
                   seed: int = 1) -> tuple[list[dict], dict]:
    """The run's model, continuously, on the recorded crank trace (sorted by stamp): LiveSim blocks
    into a StreamMonitor with the recorded monitor settings. Returns (events as dicts, info).
    ``drop_frac``: leave out that share of the readings at random (a sensitivity probe: sim_node
    gets fewer readings than the recorder when it is starved)."""
    from valvetrain_twin.contract import CHANNELS
    from valvetrain_twin.dynamics import Stepper
    from valvetrain_twin.live_sim import LiveSim
    from valvetrain_twin.monitor import StreamMonitor

    vt = _valvetrain(derived)
    live = LiveSim(Stepper(vt, derived["model"], float(derived["spacing_deg"])))
    mon = StreamMonitor(setup["config"], derived=derived, clock=None)
    mon.set_cam_orders(setup["cam_orders"], setup["cam_orders_source"])
    c = crank[np.argsort(crank[:, 0], kind="stable")]
    if drop_frac > 0.0:
        keep = np.random.default_rng(seed).random(len(c)) >= drop_frac
        keep[:2] = True
        c = c[keep]
    ev = []
    errors = 0
    t0 = time.process_time()
    for t, phi, w in c:
        r = live.feed(float(t), float(phi), float(w) if math.isfinite(w) else None)
        if r.error:
            errors += 1
        for b in r.blocks:
            ev.extend(mon.feed(b, CHANNELS))
    ev.extend(mon.finish())
    by = {}
    for x in live.restarts:
        by[x.reason] = by.get(x.reason, 0) + 1
    return [e.to_dict() for e in ev], {"restarts_by_reason": by, "late_spans": live.counts["late"],
                                       "late_max_s": live.late_max_s, "errors": errors,
                                       "cpu_s": time.process_time() - t0}


_IDEAL_CACHE: dict = {}


def ideal_replay(crank_params: dict, derived: dict, setup: dict) -> dict:
    """The unloaded reference of a run's input: the same crank signal (profile, fluctuation,
    imperfections and seed of ``crank_params`` + ``config/twin.yaml``'s crank_publisher section)
    sampled at exactly ``rate_hz``, replayed offline as :func:`offline_replay`. Cached per signal.
    Returns {"onset_rpm", "n_float", "below": [(rpm, t [s])...], "restarts_by_reason"}."""
    import yaml

    from valvetrain_twin import crank_profile as cp
    from valvetrain_twin.contract import CHANNELS
    from valvetrain_twin.dynamics import Stepper
    from valvetrain_twin.live_sim import LiveSim
    from valvetrain_twin.monitor import StreamMonitor

    key = json.dumps({k: v for k, v in crank_params.items() if not k.startswith("wait")}, sort_keys=True)
    key += json.dumps({k: derived.get(k) for k in ("model", "spacing_deg", "valve", "config_file", "overrides")})
    if key in _IDEAL_CACHE:
        return _IDEAL_CACHE[key]
    twin = (yaml.safe_load((REPO / "config" / "twin.yaml").read_text()) or {}).get("crank_publisher", {})
    cpp = {**(twin.get("ros__parameters") or {}), **crank_params}
    prof_keys = ("rpm", "low_rpm", "high_rpm", "period_s", "ramp_s", "hold_s", "cycles", "steps_rpm", "step_s",
                 "transition_s", "csv_path")
    imp_keys = ("noise_deg", "jitter_s", "drop_prob", "stall_at_s", "stall_s", "stall_mode", "jump_at_s", "jump_deg",
                "nan_at_s", "nan_count")
    prof = cp.build_profile(cpp.get("profile", "sweep"), **{k: cpp[k] for k in prof_keys if k in cpp})
    sig = cp.CrankSignal(prof, list(cpp.get("fluctuation_orders", [])), list(cpp.get("fluctuation_amplitudes_deg", [])),
                         cp.Imperfections(**{k: cpp[k] for k in imp_keys if k in cpp}), seed=int(cpp.get("seed", 0)))
    dt = float(cpp.get("time_scale", 1.0)) / float(cpp.get("rate_hz", 1000.0))
    n = int(round(float(cpp.get("duration", 40.0)) / dt))
    live = LiveSim(Stepper(_valvetrain(derived), derived["model"], float(derived["spacing_deg"])))
    mon = StreamMonitor(setup["config"], derived=derived, clock=None)
    mon.set_cam_orders(setup["cam_orders"], setup["cam_orders_source"])
    ev = []
    for k in range(1, n + 1):
        x = sig.sample(k * dt)
        if x is None:
            continue
        r = live.feed(x.time, x.angle, x.speed)
        for b in r.blocks:
            ev.extend(mon.feed(b, CHANNELS))
    ev.extend(mon.finish())
    fl = [e for e in ev if e.kind == "float"]
    by: dict = {}
    for x in live.restarts:
        by[x.reason] = by.get(x.reason, 0) + 1
    sep, _ = separation_speed(derived)
    out = {"onset_rpm": min((e.speed_rpm for e in fl), default=math.nan), "n_float": len(fl),
           "below": [(e.speed_rpm, e.time_start_s) for e in fl if sep and e.speed_rpm < BELOW * sep],
           "restarts_by_reason": by, "readings": n, "rate_hz": 1.0 / dt}
    _IDEAL_CACHE[key] = out
    return out


def match_events(a: list[dict], b: list[dict], tol_rad: float, kinds=MATCH_KINDS,
                 same_cycle: bool = False) -> tuple[int, int, list, list]:
    """One-to-one matching of events ``a`` to ``b``: same kind (a resonance also the same order and
    target), cam-angle spans [start, end] overlapping when widened by ``tol_rad`` (``same_cycle``:
    instead, starting in the same cam revolution); the closest start wins. Returns (a matched,
    b matched, unmatched a, unmatched b), for ``kinds`` only."""
    a = [e for e in a if e.get("kind") in kinds and e.get("cam_start_rad") is not None]
    b = [e for e in b if e.get("kind") in kinds and e.get("cam_start_rad") is not None]
    by: dict = {}
    for j, o in enumerate(b):
        by.setdefault(o["kind"], []).append(j)
    for k in by:
        by[k].sort(key=lambda j: b[j]["cam_start_rad"])
    starts = {k: np.array([b[j]["cam_start_rad"] for j in v]) for k, v in by.items()}
    used: set[int] = set()
    miss_a = []
    for e in a:
        idx = by.get(e["kind"], [])
        if not idx:
            miss_a.append(e)
            continue
        s0, s1 = e["cam_start_rad"] - tol_rad, e["cam_end_rad"] + tol_rad
        if same_cycle:
            k = math.floor(e["cam_start_rad"] / (2 * math.pi))
            s0, s1 = 2 * math.pi * k, 2 * math.pi * (k + 1) - 1e-12
        st = starts[e["kind"]]
        lo = max(0, int(np.searchsorted(st, s0 - 20.0)))      # spans are far shorter than 20 rad (resonances: longer)
        lo = 0 if e["kind"] == "resonance" else lo
        best, bd = None, math.inf
        for q in range(lo, len(idx)):
            j = idx[q]
            o = b[j]
            if o["cam_start_rad"] > s1:
                break
            if j in used or (o["cam_start_rad"] < s0 if same_cycle else o["cam_end_rad"] < s0):
                continue
            if e["kind"] == "resonance" and (e.get("order"), e.get("target")) != (o.get("order"), o.get("target")):
                continue
            d = abs(o["cam_start_rad"] - e["cam_start_rad"])
            if d < bd:
                best, bd = j, d
        if best is None:
            miss_a.append(e)
        else:
            used.add(best)
    miss_b = [o for j, o in enumerate(b) if j not in used]
    return len(a) - len(miss_a), len(used), miss_a, miss_b


def _published_fields(summary: dict) -> dict:
    """The published / recorded / missing figures the demo's summary carries (outside the diagnostics):
    every scalar under a key naming one of them, e.g. ``published.crank_angle`` or
    ``extras.recording.crank.recorded``."""
    out = {}

    def walk(d, p, hit):
        for k, v in d.items():
            if str(k).startswith(("diagnostics", "derived", "monitor_params", "events")):
                continue
            q = f"{p}{k}"
            h = hit or bool(re.search(r"published|recorded|missing|recording", str(k), re.I))
            if isinstance(v, dict):
                walk(v, q + ".", h)
            elif h and not isinstance(v, list):
                out[q] = v

    walk(summary, "", False)
    return out


def analyze_run(run: Run) -> dict:
    from valvetrain_twin.analysis.bag_analysis import load_bag, monitor_setup

    d = run.dir
    f: dict = {"rc": run.rc, "problems": []}
    try:
        summary = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        f["problems"].append(f"no summary.json ({exc})")
        return f
    f["node_exit"] = summary.get("exit_codes", {})
    f["demo_wall_s"] = summary.get("wall_s")
    ex = summary.get("extras", {}) or {}
    f["demo_offline"] = ex.get("live_events_found_offline", "n/a")
    events = []
    try:
        events = [json.loads(ln) for ln in (d / "events.jsonl").read_text().splitlines() if ln.strip()]
    except (OSError, ValueError) as exc:
        f["problems"].append(f"events.jsonl unreadable ({exc})")
    f["events_live"] = len(events)
    restarts = [e for e in events if e.get("kind") == "restart"]
    rby: dict = {}
    for e in restarts:
        rby[e.get("reason", "?")] = rby.get(e.get("reason", "?"), 0) + 1
    f["restarts_by_reason"] = rby
    floats = [e for e in events if e.get("kind") == "float" and e.get("speed_rpm") is not None]
    f["n_float"] = len(floats)
    f["n_bounce"] = sum(1 for e in events if e.get("kind") == "bounce")
    f["n_resonance"] = sum(1 for e in events if e.get("kind") == "resonance")
    f["onset_rpm"] = min(e["speed_rpm"] for e in floats) if floats else math.nan
    f["first_float_rpm"] = min(floats, key=lambda e: e["time_start_s"])["speed_rpm"] if floats else math.nan
    # sim_node's diagnostics as the demo saw them last
    diag = summary.get("diagnostics", {}) or {}
    dyn = (diag.get("sim_node: dynamics") or {}).get("values", {}) or {}
    inp = (diag.get("sim_node: crank input") or {}).get("values", {}) or {}
    mon = (diag.get("monitor_node: valvetrain monitor") or {}).get("values", {}) or {}
    f["sim_diag"] = {k: dyn.get(k) for k in ("restarts", "late_spans", "late_max_s", "restarts_by_reason")}
    f["sim_readings"] = inp.get("readings")
    f["input_faults"] = {k: v for k, v in inp.items() if k.endswith("_count") and v not in ("0", 0)}
    # the bag
    bagdir = d / "bag"
    if not bagdir.exists():
        f["problems"].append("no bag")
        return f
    derived_all, mparams_all, diags = _read_small_topics(bagdir)
    bag = load_bag(bagdir)
    if not derived_all:
        f["problems"].append("no valvetrain/derived in the bag")
        return f
    der = derived_all[0]
    f["model"], f["spacing_deg"] = der.get("model"), float(der.get("spacing_deg"))
    keys = ("model", "spacing_deg", "valve", "config_file", "overrides", "typed_overrides")
    variants = {json.dumps({k: x.get(k) for k in keys}, sort_keys=True) for x in derived_all}
    mvariants = {json.dumps(x.get("params"), sort_keys=True) for x in mparams_all}
    applied = [ln for ln in (d / "sim_node.log").read_text(errors="replace").splitlines()
               if "applied from the next block" in ln] if (d / "sim_node.log").exists() else []
    f["disturbed"] = ""
    if len(variants) > 1 or len(mvariants) > 1 or applied:
        f["disturbed"] = (f"sim_node settings changed during the run ({len(variants)} variants of "
                          f"valvetrain/derived: {sorted(variants)}; {len(mvariants)} monitor settings; "
                          f"log: {applied[:2]})")
    sep, note = separation_speed(der)
    f["sep_rpm"], f["sep_note"] = sep, note
    if sep and floats:
        f["onset_dev_pct"] = 100.0 * (f["onset_rpm"] / sep - 1.0)
        f["first_dev_pct"] = 100.0 * (f["first_float_rpm"] / sep - 1.0)
        low = [e for e in floats if e["speed_rpm"] < BELOW * sep]
    else:
        f["onset_dev_pct"] = f["first_dev_pct"] = math.nan
        low = []
    f["n_below"] = len(low)
    # completeness
    topics = {n.lstrip("/"): cnt for n, (_t, cnt) in bag.topics.items()}
    crank_pub = None
    f["crank_log"] = ""
    try:
        txt = (d / "crank_publisher.log").read_text(errors="replace")
        m = re.search(r"(\d+) (?:messages|readings) published", txt)
        crank_pub = int(m.group(1)) if m else None
        m = re.search(r"reached: (.*?)(; exiting|$)", txt, re.M)
        f["crank_log"] = m.group(1) if m else ""
    except OSError:
        pass
    samples_pub = int(dyn["samples_published"]) if dyn.get("samples_published") else None
    blocks_pub = int(dyn["blocks_published"]) if dyn.get("blocks_published") else None
    ev_pub = None
    if mon.get("events published") is not None and dyn.get("restarts") is not None:
        ev_pub = int(mon["events published"]) + int(dyn["restarts"])
    f["complete"] = {
        "crank": (crank_pub, int(bag.crank.shape[0])),   # readings (crank_angle or crank_readings)
        "samples": (samples_pub, int(bag.samples.shape[0])),
        "blocks": (blocks_pub, topics.get("valvetrain/samples")),
        "events": (ev_pub if ev_pub is not None else len(events), topics.get("valvetrain/events")),
    }
    f["monitor_got"] = (samples_pub, int(mon["samples"]) if str(mon.get("samples", "")).isdigit() else None,
                        blocks_pub, int(mon["blocks"]) if str(mon.get("blocks", "")).isdigit() else None)
    f["events_demo_vs_bag"] = (len(events), len(bag.live_events))
    f["complete_ok"] = all(a is not None and a == b for a, b in f["complete"].values())
    f["summary_fields"] = _published_fields(summary) or "n/a"
    # the demo's own completeness check (where this version of the demo writes one)
    f["demo_recording"] = ex.get("recording_complete", "n/a")
    f["demo_recording_lines"] = ex.get("recording_lines") or []
    f["recorder_stats"] = None
    try:
        import yaml

        meta = yaml.safe_load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        cd = meta.get("custom_data") or {}
        rs = cd.get("recorder_stats")
        if rs:
            rs = json.loads(rs) if isinstance(rs, str) else rs
            tot = {k: sum((rs.get(k) or {}).values()) for k in ("received", "dropped_queue_full", "lost_in_middleware")}
            f["recorder_stats"] = (f"received {tot['received']}, dropped (queue full) {tot['dropped_queue_full']}, "
                                   f"lost in the middleware {tot['lost_in_middleware']}, crank received "
                                   f"{(rs.get('received') or {}).get('/crank_angle') or (rs.get('received') or {}).get('/crank_readings')}")
    except Exception:  # noqa: BLE001 - optional
        pass
    f["bag_recovered"], f["bag_warnings"] = bag.recovered, bag.warnings
    # crank stamp gaps
    c = bag.crank[np.argsort(bag.crank[:, 0], kind="stable")] if bag.crank.size else np.zeros((0, 3))
    dt = np.diff(c[:, 0]) if len(c) > 1 else np.zeros(0)
    f["gaps_5ms"] = int((dt > GAP_S).sum())
    f["gap_max_ms"] = float(dt.max() * 1e3) if dt.size else math.nan
    f["gaps_20ms"] = int((dt > 0.02).sum())
    f["crank_back"] = int((np.diff(c[:, 1]) < 0).sum()) if len(c) > 1 else 0
    # the model offline, continuously, on the recorded crank trace
    setup = monitor_setup(bag, None)
    f["monitor_source"] = setup["source"]
    off, info = offline_replay(bag.crank, der, setup)
    f["offline_info"] = info
    f["offline_counts"] = {k: sum(1 for e in off if e["kind"] == k) for k in sorted({e["kind"] for e in off})}
    tol = 1.01 * math.radians(f["spacing_deg"])
    live_ev = [e for e in events if e.get("kind") != "restart"]
    ml, mo, miss_l, miss_o = match_events(live_ev, off, tol)
    f["match"] = {"live": sum(1 for e in live_ev if e.get("kind") in MATCH_KINDS), "live_matched": ml,
                  "offline": sum(1 for e in off if e.get("kind") in MATCH_KINDS), "offline_matched": mo}
    rl, ro, _, _ = match_events(live_ev, off, tol, kinds=("resonance",))
    f["match_resonance"] = (rl, f["n_resonance"], ro, sum(1 for e in off if e["kind"] == "resonance"))
    f["unmatched_live"] = [_brief(e) for e in miss_l[:8]]
    f["unmatched_offline"] = [_brief(e) for e in miss_o[:8]]
    lc, oc, _, _ = match_events(live_ev, off, tol, same_cycle=True)
    f["match_cycle"] = (lc, oc)
    f["sensitivity"] = None
    n_bag = int(bag.crank.shape[0])
    got = int(f["sim_readings"]) if str(f.get("sim_readings") or "").isdigit() else None
    if (ml < f["match"]["live"] or mo < f["match"]["offline"]) and got is not None and 0 < got < n_bag:
        frac = 1.0 - got / n_bag
        thin, _ = offline_replay(bag.crank, der, setup, drop_frac=frac)
        a_, b_, _, _ = match_events(off, thin, tol)
        f["sensitivity"] = {"drop_pct": 100.0 * frac, "full_matched": a_, "full": f["match"]["offline"],
                            "thinned_matched": b_, "thinned": sum(1 for e in thin if e["kind"] in MATCH_KINDS)}
    try:
        f["ideal"] = ideal_replay(summary.get("crank_params") or {}, der, setup)
    except Exception as exc:  # noqa: BLE001 - a reference, not a figure of the run
        f["ideal"] = {"error": f"{type(exc).__name__}: {exc}"}
    off_floats = [e for e in off if e["kind"] == "float"]
    f["offline_onset_rpm"] = min(e["speed_rpm"] for e in off_floats) if off_floats else math.nan
    f["offline_below"] = sum(1 for e in off_floats if sep and e["speed_rpm"] < BELOW * sep)
    # what was near each float below 0.98 x separation speed
    f["below_detail"] = [_near(e, restarts, c, off, tol, diags)
                         for e in sorted(low, key=lambda e: e["time_start_s"])[:10]]
    return f


def _brief(e: dict) -> str:
    return (f"{e['kind']} cam {math.degrees(e['cam_start_rad']):.1f}-{math.degrees(e['cam_end_rad']):.1f} deg "
            f"(cycle {int(e['cam_start_rad'] // (2 * math.pi))}) at {e.get('speed_rpm', math.nan):.0f} rpm")


def _near(e: dict, restarts: list[dict], c: np.ndarray, off: list[dict], tol: float, diags: list[dict]) -> str:
    t = e["time_start_s"]
    rs = [r for r in restarts if r.get("time_s") is not None and r["time_s"] <= t + 0.01]
    rtxt = (f"last restart {t - rs[-1]['time_s']:.2f} s before ({rs[-1].get('reason')}, "
            f"{rs[-1].get('engine_rpm', math.nan):.0f} rpm)") if rs else "no restart before it"
    w = (c[:, 0] > t - 0.5) & (c[:, 0] <= t + 0.02) if len(c) else np.zeros(0, bool)
    txt_gap = "no crank readings near it"
    if w.sum() > 1:
        cc = c[w]
        dd = np.diff(cc[:, 0])
        k = int(np.argmax(dd))
        txt_gap = (f"largest crank stamp gap in the 0.5 s before {dd[k] * 1e3:.1f} ms ending {t - cc[k + 1, 0]:.3f} s "
                   f"before; {int((dd > 0.02).sum())} spans > 20 ms")
    hit = match_events([e], off, tol)[0]
    dg = [x for x in diags if x["name"] == "sim_node: dynamics" and x["t"] >= t]
    dtxt = (f"sim_node diagnostics next: restarts {dg[0].get('restarts')}, late_spans {dg[0].get('late_spans')}, "
            f"late_max_s {dg[0].get('late_max_s')}") if dg else "no later sim_node diagnostics"
    return (f"{_brief(e)}, t+{t - (c[0, 0] if len(c) else 0):.2f} s: {rtxt}; {txt_gap}; "
            f"{'also offline' if hit else 'NOT offline'}; {dtxt}")


# ----------------------------------------------------------------------------------- report

def _f(x, fmt="{:.0f}", na="n/a"):
    try:
        return na if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)
    except (TypeError, ValueError):
        return str(x)


def run_ok(f: dict) -> bool:
    return f.get("rc") == 0 and bool(f.get("node_exit")) and all(v == 0 for v in f["node_exit"].values())


def table(runs: list[Run]) -> list[str]:
    hdr = (f"{'condition':9s} {'run':8s} {'exit':>4s} {'wall':>5s} {'onset':>6s} {'dev%':>6s} {'first':>6s} "
           f"{'float':>5s} {'<0.98':>5s} {'live->off':>9s} {'off->live':>9s} {'demo off':>9s} "
           f"{'crank pub/bag':>13s} {'samples pub/bag':>17s} {'ev pub/bag':>10s} {'gaps>5ms':>8s} {'max ms':>6s} "
           f"{'restarts':>8s} {'late':>4s} {'late max':>8s} {'readings':>8s} {'monitor got':>11s} {'demo rec':>8s}")
    out = [hdr, "-" * len(hdr)]
    for r in runs:
        f = r.fig
        if not f.get("complete"):
            out.append(f"{r.condition:9s} {r.label:8s} {_f(f.get('rc')):>4s}  -- {'; '.join(f.get('problems', []))}")
            continue
        m = f["match"]
        cp = f["complete"]
        sd = f["sim_diag"]
        out.append(
            f"{r.condition:9s} {r.label:8s} {_f(f['rc']) + ('' if run_ok(f) else '!'):>4s} {_f(f.get('demo_wall_s')):>5s} "
            f"{_f(f['onset_rpm']):>6s} {_f(f['onset_dev_pct'], '{:+.2f}'):>6s} {_f(f['first_float_rpm']):>6s} "
            f"{f['n_float']:>5d} {f['n_below']:>5d} {m['live_matched']:>4d}/{m['live']:<4d} "
            f"{m['offline_matched']:>4d}/{m['offline']:<4d} {str(f['demo_offline']):>9s} "
            f"{_f(cp['crank'][0]):>6s}/{_f(cp['crank'][1]):<6s} {_f(cp['samples'][0]):>8s}/{_f(cp['samples'][1]):<8s} "
            f"{_f(cp['events'][0]):>4s}/{_f(cp['events'][1]):<5s} {f['gaps_5ms']:>8d} {_f(f['gap_max_ms'], '{:.1f}'):>6s} "
            f"{_f(sd.get('restarts')):>8s} {_f(sd.get('late_spans')):>4s} {_f(sd.get('late_max_s')):>8s} "
            f"{_f(f.get('sim_readings')):>8s} {_f(f['monitor_got'][1]):>11s} "
            f"{ {True: 'complete', False: 'INCOMPL.'}.get(f.get('demo_recording'), 'n/a'):>8s}"
            + ("  DISTURBED" if f.get("disturbed") else ""))
    return out


def condition_summary(cond: str, runs: list[Run]) -> tuple[list[str], list[str]]:
    """(lines, missed targets) of one condition's default runs."""
    fs = [r.fig for r in runs]
    good = [f for f in fs if f.get("complete")]
    miss = []
    lines = []
    all0 = all(run_ok(f) for f in fs)
    if not all0:
        miss.append(f"{cond}: not every run exited 0 ({[f.get('rc') for f in fs]}, nodes "
                    f"{[f.get('node_exit') for f in fs]})")
    on = [f["onset_rpm"] for f in good if math.isfinite(f.get("onset_rpm", math.nan))]
    dev = [f["onset_dev_pct"] for f in good if math.isfinite(f.get("onset_dev_pct", math.nan))]
    first = [f["first_float_rpm"] for f in good if math.isfinite(f.get("first_float_rpm", math.nan))]
    seps = sorted({f["sep_rpm"] for f in good if f.get("sep_rpm")})
    below = sum(f["n_below"] for f in good)
    ml = sum(f["match"]["live_matched"] for f in good)
    nl = sum(f["match"]["live"] for f in good)
    mo = sum(f["match"]["offline_matched"] for f in good)
    no = sum(f["match"]["offline"] for f in good)
    demo_ok = sum(1 for f in good if _xy_ok(f["demo_offline"]))
    comp = sum(1 for f in good if f["complete_ok"] and f.get("demo_recording") is not False)
    demo_rec = [f.get("demo_recording") for f in good]
    gaps = [f["gaps_5ms"] for f in good]
    gmax = [f["gap_max_ms"] for f in good]
    late = [int(f["sim_diag"]["late_spans"]) for f in good if f["sim_diag"].get("late_spans") is not None]
    lmax = [float(f["sim_diag"]["late_max_s"]) for f in good if f["sim_diag"].get("late_max_s") is not None]
    dist = [f for f in good if f.get("disturbed")]
    sim_pct = [100.0 * int(f["sim_readings"]) / f["complete"]["crank"][0] for f in good
               if str(f.get("sim_readings") or "").isdigit() and f["complete"]["crank"][0]]
    mon_pct = [100.0 * f["monitor_got"][1] / f["monitor_got"][0] for f in good
               if f["monitor_got"][0] and f["monitor_got"][1] is not None]
    mon_loss = sum(1 for f in good if f["monitor_got"][0] and f["monitor_got"][1] is not None
                   and f["monitor_got"][1] < f["monitor_got"][0])
    crank_rate = [f["complete"]["crank"][0] / f["ideal"]["readings"] * 100.0 for f in good
                  if f["complete"]["crank"][0] and (f.get("ideal") or {}).get("readings")]
    lines.append(
        f"{cond}: {len(fs)} run(s), all exit 0: {'yes' if all0 else 'NO'}; onset {_f(min(on) if on else None)}–"
        f"{_f(max(on) if on else None)} rpm = {_f(min(dev) if dev else None, '{:+.2f}')}…"
        f"{_f(max(dev) if dev else None, '{:+.2f}')} % "
        f"of the dynamic separation speed {', '.join(f'{s:.1f}' for s in seps) or 'n/a'} rpm (first float in time "
        f"{_f(min(first) if first else None)}–{_f(max(first) if first else None)} rpm); floats below 0.98x: {below}; "
        f"live float/bounce found offline {ml}/{nl}, offline found live {mo}/{no}; demo's own offline check all "
        f"found in {demo_ok}/{len(good)} runs; bag complete in {comp}/{len(good)} runs (the demo's own check: "
        f"{sum(1 for x in demo_rec if x is True)} complete, {sum(1 for x in demo_rec if x is False)} incomplete, "
        f"{sum(1 for x in demo_rec if x not in (True, False))} n/a); crank stamp gaps > 5 ms "
        f"{_f(min(gaps) if gaps else None)}–{_f(max(gaps) if gaps else None)} per run (longest "
        f"{_f(max(gmax) if gmax else None, '{:.1f}')} ms); sim_node late spans {_f(min(late) if late else None)}–"
        f"{_f(max(late) if late else None)} (longest {_f(max(lmax) if lmax else None, '{:.3f}')} s)"
        + (f"; {len(dist)} run(s) DISTURBED by a foreign node" if dist else ""))
    lines.append(
        f"{cond}: the live chain: crank_publisher published {_f(min(crank_rate) if crank_rate else None, '{:.1f}')}–"
        f"{_f(max(crank_rate) if crank_rate else None, '{:.1f}')} % of the profile's readings; sim_node got "
        f"{_f(min(sim_pct) if sim_pct else None, '{:.1f}')}–{_f(max(sim_pct) if sim_pct else None, '{:.1f}')} % of "
        f"the published ones; monitor_node got {_f(min(mon_pct) if mon_pct else None, '{:.2f}')}–"
        f"{_f(max(mon_pct) if mon_pct else None, '{:.2f}')} % of the published samples (blocks lost in "
        f"{mon_loss}/{len(good)} runs)")
    if not on or not dev or min(dev) < -100 * ONSET_TOL or max(dev) > 100 * ONSET_TOL or len(on) < len(good):
        miss.append(f"{cond}: float onset outside ±{100 * ONSET_TOL:.0f} % (or no float) in some run: "
                    f"{[_f(x, '{:+.2f}') for x in dev]}")
    if below:
        miss.append(f"{cond}: {below} live float event(s) below 0.98 x the separation speed")
    if ml < nl or mo < no:
        miss.append(f"{cond}: live vs offline float/bounce events not all matched ({ml}/{nl} live, {mo}/{no} offline)")
    if demo_ok < len(good):
        miss.append(f"{cond}: the demo's offline analysis missed live events in {len(good) - demo_ok} run(s)")
    if comp < len(good):
        miss.append(f"{cond}: bag incomplete in {len(good) - comp} run(s)")
    if dist:
        miss.append(f"{cond}: {len(dist)} run(s) disturbed by another session's node on the same DDS domain")
    if len(good) < len(fs):
        miss.append(f"{cond}: {len(fs) - len(good)} run(s) without figures")
    return lines, miss


def _xy_ok(s) -> bool:
    m = re.match(r"\s*(\d+)\s*/\s*(\d+)", str(s))
    return bool(m) and m.group(1) == m.group(2)


def detail_lines(r: Run) -> list[str]:
    f = r.fig
    out = []
    if not f.get("complete"):
        return [f"  {r.condition} {r.label}: {'; '.join(f.get('problems', [])) or 'no figures'}"]
    head = (f"  {r.condition} {r.label} ({r.profile}, {r.dir}): domain {r.domain}, load before {r.load_before}; "
            f"model {f['model']} at {f['spacing_deg']:g} cam deg, separation {_f(f['sep_rpm'], '{:.1f}')} rpm "
            f"({f['sep_note']}); live events float {f['n_float']}, bounce {f['n_bounce']}, resonance {f['n_resonance']}; "
            f"offline {f['offline_counts']} (onset {_f(f['offline_onset_rpm'])} rpm, below 0.98x {f['offline_below']}; "
            f"replay {f['offline_info']['cpu_s']:.0f} s CPU, restarts {f['offline_info']['restarts_by_reason']}, "
            f"late spans {f['offline_info']['late_spans']}, errors {f['offline_info']['errors']}); resonances matched "
            f"live {f['match_resonance'][0]}/{f['match_resonance'][1]}, "
            f"offline {f['match_resonance'][2]}/{f['match_resonance'][3]}")
    out.append(head)
    out.append(f"    restarts (events) {f['restarts_by_reason']}; sim_node {f['sim_diag']}, readings {f['sim_readings']}, "
               f"input faults {f['input_faults'] or 'none'}; crank angle steps back after stamp sort {f['crank_back']}, "
               f"stamp gaps > 20 ms {f['gaps_20ms']}; monitor settings {f['monitor_source']}; "
               f"events demo/bag {f['events_demo_vs_bag'][0]}/{f['events_demo_vs_bag'][1]}; blocks pub/bag "
               f"{f['complete']['blocks'][0]}/{f['complete']['blocks'][1]}")
    for ln in f.get("demo_recording_lines") or []:
        out.append(f"    demo: {ln}")
    sf = f["summary_fields"]
    if isinstance(sf, dict) and len(sf) > 12:
        sf = {k: v for k, v in sf.items() if k.startswith("published.") or k.endswith(("recorded", "published", "missing"))}
    out.append(f"    summary published/recorded/missing fields: {sf}; recorder_stats: "
               f"{f['recorder_stats'] or 'n/a'}"
               + (f"; bag recovered, warnings {f['bag_warnings']}" if f['bag_recovered'] else ""))
    mg = f["monitor_got"]
    idl = f.get("ideal") or {}
    out.append(f"    monitor_node got {mg[1]}/{mg[0]} samples in {mg[3]}/{mg[2]} blocks; unloaded reference (the same "
               f"crank signal at exactly {_f(idl.get('rate_hz'))} Hz, offline): "
               + (f"onset {_f(idl.get('onset_rpm'))} rpm, {idl.get('n_float')} floats, below 0.98x "
                  f"{[(round(a), round(b, 2)) for a, b in idl.get('below', [])]}, restarts {idl.get('restarts_by_reason')}"
                  if "error" not in idl else idl["error"]))
    out.append(f"    crank_publisher: {f.get('crank_log') or 'n/a'}; live/offline float+bounce matched in the same "
               f"cam revolution {f['match_cycle'][0]}/{f['match']['live']} live, "
               f"{f['match_cycle'][1]}/{f['match']['offline']} offline")
    if f.get("sensitivity"):
        z = f["sensitivity"]
        out.append(f"    sensitivity: offline with {z['drop_pct']:.1f} % of the readings left out at random (the share "
                   f"sim_node did not get): full replay's float/bounce found {z['full_matched']}/{z['full']}, the "
                   f"thinned replay's found {z['thinned_matched']}/{z['thinned']}")
    if f.get("disturbed"):
        out.append(f"    DISTURBED: {f['disturbed']}")
    for x in f["below_detail"]:
        out.append(f"    below 0.98x: {x}")
    for x in f["unmatched_live"]:
        out.append(f"    live, not offline: {x}")
    for x in f["unmatched_offline"]:
        out.append(f"    offline, not live: {x}")
    return out


# ----------------------------------------------------------------------------------- soak

def soak_short(loaded: bool, out: Path, printer=print) -> tuple[list[str], list[str]]:
    """test/test_soak.py's short form: 3 reference cycles unloaded, 16 soak cycles (under 2 burners when
    ``loaded``), 30 s of engine time each at time scale 50, recorder on. Returns (lines, missed)."""
    from benchmarks.bench_soak import compare_verdicts, run_soak, soak_env, summary_lines

    period = 30.0
    kw = dict(time_scale=50.0, spacing_deg=1.0, period_s=period, low_rpm=700.0, high_rpm=2700.0, rate_hz=500.0,
              record=True, printer=lambda _t: None)
    d, note = free_domain()
    env = child_env(soak_env(d))
    printer(f"  soak reference: 3 cycles, unloaded, domain {d} {note}; load {loadavg()}")
    ref = run_soak(3 * period, out_dir=out / "reference", env=env, **kw)
    d, note = free_domain()
    env = child_env(soak_env(d))
    printer(f"  soak: 16 cycles, {'2 burners' if loaded else 'unloaded'}, domain {d} {note}; load {loadavg()}")
    if loaded:
        with Burners(2) as b:
            res = run_soak(16 * period, out_dir=out / "soak", env=env, **kw)
        burn = f"; burners got {', '.join(f'{x:.0f}' for x in b.cpu_pct)} % of a core"
    else:
        res = run_soak(16 * period, out_dir=out / "soak", env=env, **kw)
        burn = ""
    diffs = compare_verdicts(ref.cycles, res.cycles)
    lines = [f"soak short form (reference unloaded, soak {'under 2 burners' if loaded else 'unloaded'}{burn}):"]
    lines += ["  " + ln for ln in summary_lines(res, ref, diffs)]
    missed = []
    if diffs:
        missed.append(f"soak: verdicts changed against the unloaded reference: {diffs[:3]}")
    if res.lost_samples or res.backwards or res.resyncs:
        missed.append(f"soak: {res.lost_samples} lost, {res.backwards} back, {res.resyncs} discontinuities")
    if not all(v == 0 for v in res.exit_codes.values()):
        missed.append(f"soak: exit codes {res.exit_codes}")
    (out / "soak.json").write_text(json.dumps({"soak": res.to_dict(), "reference": ref.to_dict(),
                                               "verdict_diffs": diffs}, indent=1, default=str))
    return lines, missed


# ----------------------------------------------------------------------------------- main

def _load_existing(out: Path) -> list[Run]:
    runs = []
    for j in sorted(out.glob("*.run.json")):
        m = json.loads(j.read_text())
        name = j.name[: -len(".run.json")]
        r = Run(m["condition"], name.split("_", 1)[1] if "_" in name else name, m["profile"], out / name,
                rc=m["rc"], wall_s=m["wall_s"], domain=m["domain"], domain_note=m["domain_note"],
                load_before=m["load_before"])
        runs.append(r)
    return runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10, help="default demo runs per condition (default 10)")
    ap.add_argument("--duration", type=float, default=40.0, help="demo duration [s of profile time] (default 40)")
    ap.add_argument("--no-idle", action="store_true", help="skip the idle condition")
    ap.add_argument("--no-load", action="store_true", help="skip the 2-burner condition")
    ap.add_argument("--quick", action="store_true", help="2 runs per condition, no soak")
    ap.add_argument("--no-soak", action="store_true", help="skip the soak short form")
    ap.add_argument("--no-faults", action="store_true", help="skip the faults-profile run")
    ap.add_argument("--out", default=None, help="folder for the runs (default runs/bench_verdicts_<date>_<time>)")
    ap.add_argument("--analyze-only", action="store_true", help="analyse the runs already in --out (no new runs)")
    a = ap.parse_args(argv)
    if a.quick:
        a.runs, a.no_soak = min(a.runs, 2), True
    if a.analyze_only and not a.out:
        ap.error("--analyze-only needs --out")
    out = Path(a.out) if a.out else REPO / "runs" / f"bench_verdicts_{_dt.datetime.now():%Y%m%d_%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    conds = ([] if a.no_idle else ["idle"]) + ([] if a.no_load else ["2 burners"])
    if not conds:
        ap.error("--no-idle and --no-load leave nothing to run")
    print("bench_verdicts: " + machine_line())
    if a.analyze_only:
        print(f"  re-analysing the runs in {out} (load average now {loadavg()})")
    else:
        print(f"  load average before {loadavg()}; out {out}; {a.runs} default run(s) of {a.duration:g} s per condition "
              f"({', '.join(conds)}), faults run {'no' if a.no_faults else 'yes'}, soak {'no' if a.no_soak else 'yes'}")
    t_start = time.monotonic()
    burn_cpu: dict[str, list[float]] = {}
    if not a.analyze_only:
        print(f"  dynamics kernels (ohc): {warm_up_kernels('ohc')}")
    if a.analyze_only:
        runs = _load_existing(out)
    else:
        runs = []
        faults_cond = conds[-1]
        for cond in conds:
            plan = [Run(cond, f"{i + 1:02d}", "overspeed", out / f"{'idle' if cond == 'idle' else 'load'}_{i + 1:02d}")
                    for i in range(a.runs)]
            if not a.no_faults and cond == faults_cond:
                plan.append(Run(cond, "faults", "faults", out / f"{'idle' if cond == 'idle' else 'load'}_faults"))
            print(f"{cond}: {len(plan)} demo run(s) ...")
            if cond == "idle":
                for r in plan:
                    run_demo(r, a.duration)
            else:
                with Burners(2) as b:
                    time.sleep(2.0)
                    for r in plan:
                        run_demo(r, a.duration)
                burn_cpu[cond] = b.cpu_pct
                print(f"  burners got {', '.join(f'{x:.0f}' for x in b.cpu_pct)} % of a core each")
            runs += plan
    print(f"analysing {len(runs)} run(s) (offline replay of each bag; no burners) ...")
    for r in runs:
        try:
            r.fig = analyze_run(r)
        except Exception as exc:  # noqa: BLE001 - report, go on
            import traceback

            r.fig = {"rc": r.rc, "problems": [f"analysis failed: {type(exc).__name__}: {exc}"]}
            traceback.print_exc()
    (out / "figures.json").write_text(json.dumps([{"condition": r.condition, "label": r.label, "profile": r.profile,
                                                   "dir": str(r.dir), "domain": r.domain, "load_before": r.load_before,
                                                   "wall_s": r.wall_s, **r.fig} for r in runs], indent=1, default=str))
    soak_lines, soak_missed = [], []
    if not a.no_soak and not a.analyze_only:
        print("soak short form ...")
        try:
            soak_lines, soak_missed = soak_short("2 burners" in conds, out / "soak")
        except Exception as exc:  # noqa: BLE001
            soak_lines, soak_missed = [f"soak failed: {type(exc).__name__}: {exc}"], ["soak: did not run"]

    print()
    print("== verdicts under load ==")
    print(machine_line())
    print(f"demo: profile overspeed, {a.duration:g} s; separation speed from `valvetrain-twin float-speed` with the "
          f"run's model/spacing; targets: exit 0, onset within ±{100 * ONSET_TOL:.0f} %, 0 floats below {BELOW} x, "
          f"live = offline (float/bounce), bag complete")
    for cond, pct in burn_cpu.items():
        print(f"{cond}: the burners got {', '.join(f'{x:.0f}' for x in pct)} % of a core each over the condition")
    print()
    for ln in table(runs):
        print(ln)
    print()
    missed: list[str] = []
    for cond in conds:
        rs = [r for r in runs if r.condition == cond and r.profile == "overspeed"]
        if not rs:
            continue
        lines, m = condition_summary(cond, rs)
        for ln in lines:
            print(ln)
        missed += m
    for r in runs:
        if r.profile != "faults":
            continue
        f = r.fig
        if not f.get("complete"):
            print(f"faults run ({r.condition}): no figures: {f.get('problems')}")
            missed.append("faults run: no figures")
            continue
        print(f"faults run ({r.condition}): exit {f['rc']} (nodes {f['node_exit']}); onset {_f(f['onset_rpm'])} rpm "
              f"({_f(f['onset_dev_pct'], '{:+.2f}')} %), floats below 0.98x: {f['n_below']}; restarts by reason "
              f"{f['restarts_by_reason']} (offline replay: {f['offline_info']['restarts_by_reason']}); input faults "
              f"{f['input_faults']}; live float/bounce found offline {f['match']['live_matched']}/{f['match']['live']}, "
              f"offline found live {f['match']['offline_matched']}/{f['match']['offline']}; demo's offline {f['demo_offline']}")
        idl = f.get("ideal") or {}
        if "onset_rpm" in idl:
            print(f"  unloaded reference of the same input (the faults signal, same seed, at exactly "
                  f"{idl['rate_hz']:.0f} Hz, offline): onset {idl['onset_rpm']:.0f} rpm, floats below 0.98x "
                  f"{[(round(a), round(b, 2)) for a, b in idl['below']]} (rpm, profile s); restarts {idl['restarts_by_reason']}")
        if not run_ok(f):
            missed.append(f"faults run: exit {f['rc']}, nodes {f['node_exit']}")
        if f["n_below"]:
            missed.append(f"faults run: {f['n_below']} float(s) below 0.98 x the separation speed")
        if f.get("disturbed"):
            missed.append("faults run: disturbed by a foreign node")
    for ln in soak_lines:
        print(ln)
    missed += soak_missed
    print()
    print("per run:")
    for r in runs:
        for ln in detail_lines(r):
            print(ln)
    print()
    print(f"total wall {time.monotonic() - t_start:.0f} s; load average now {loadavg()}; figures: {out / 'figures.json'}")
    if missed:
        print(f"TARGETS MISSED ({len(missed)}):")
        for m in missed:
            print("  - " + m)
        return 1
    print("all targets met")
    return 0


if __name__ == "__main__":
    sys.exit(main())
