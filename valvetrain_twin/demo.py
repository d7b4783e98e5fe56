"""Process orchestration of ``valvetrain-twin demo``: the whole twin, end to end, on one machine.

The nodes run as separate processes (``python -m valvetrain_twin.ros.<node> --ros-args ...``) on
an isolated localhost DDS domain (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a random
``ROS_DOMAIN_ID`` unless one is given). Order: the numba kernels are compiled (first run) or loaded
in this process (:func:`warm_up_kernels`); sim_node, monitor_node and the extra processes start
next; when sim_node and the monitor are subscribed (waited for as long as they make progress:
:data:`STARTUP_NO_PROGRESS_S`), crank_publisher starts with a finite
``duration``; when it has finished its profile the others are stopped with SIGINT (SIGTERM and
SIGKILL after a grace period) and the run is summarised from what this process heard on
``valvetrain/events``, ``/diagnostics``, ``valvetrain/derived`` and ``valvetrain/samples``.

Hooks for other layers (the recorder, Rerun output) — no edit of this file needed:

* :data:`EXTRA_PROCESSES` — callables ``f(ctx: DemoContext) -> list[ProcessSpec]``; their processes
  start with sim/monitor (before the crank) and are stopped with SIGINT after it, like the nodes.
* :data:`POST_RUN_HOOKS` — callables ``f(ctx: DemoContext, summary: dict) -> dict | None`` run after
  all processes stopped (e.g. convert the bag to a Rerun file); a returned dict is merged into
  ``summary["extras"]`` and printed.

``ctx.out_dir`` is the run folder: ``<node>.log`` per process, ``events.jsonl``, ``summary.json``.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .config import default_config_path
from .contract import CAMSHAFT_SAMPLES
from .errors import InputError, TwinError
from .startup import BusyWatch, wait_ready
from .units import CRANK_PER_CAM, RPM


@dataclass
class ProcessSpec:
    """A child process of the demo: ``argv`` run with the demo's DDS environment (+ ``env``)."""

    name: str
    argv: list[str]
    env: dict[str, str] = field(default_factory=dict)
    required: bool = True          # a required process that dies early fails the run
    #: topics this process subscribes to that the demo waits for before it starts the crank
    #: (e.g. the recorder: ``("valvetrain/samples", "crank_angle")``), so that it misses nothing
    waits_for: tuple[str, ...] = ()


@dataclass
class DemoContext:
    """What hooks see: run settings, the child environment and the run folder."""

    duration: float
    profile: str
    time_scale: float
    out_dir: Path
    domain_id: int
    env: dict[str, str]
    params_file: Path
    crank_params: dict[str, Any] = field(default_factory=dict)
    derived: dict[str, Any] = field(default_factory=dict)
    #: composed (``--composed``): sim_node and monitor_node run in one ``twin_node`` process; a hook may
    #: put its node in that process too by adding ``twin_node`` arguments (before ``--ros-args``) and
    #: parameters here instead of returning a process (the recorder: ``twin_node --record``)
    composed: bool = False
    twin_args: list[str] = field(default_factory=list)
    twin_params: dict[str, Any] = field(default_factory=dict)
    #: ``demo --camshaft``: the camshaft file sim_node runs (None: the single valve) and the topic of its
    #: sample blocks (``valvetrain/samples``, or ``camshaft/samples`` with every lobe in one message)
    camshaft: str | None = None
    samples_topic: str = "valvetrain/samples"


#: f(ctx) -> list[ProcessSpec]: extra processes (recorder, ...) started with the nodes
EXTRA_PROCESSES: list[Callable[[DemoContext], list[ProcessSpec]]] = []
#: f(ctx, summary) -> dict | None: run after the processes stopped (Rerun conversion, reports, ...)
POST_RUN_HOOKS: list[Callable[[DemoContext, dict], dict | None]] = []

PROFILES = ("overspeed", "ramp", "steps", "constant", "resonance", "csv", "faults")


def node_spec(module: str, name: str, params_file: Path | None, params: dict[str, Any] | None = None,
              required: bool = True) -> ProcessSpec:
    """ProcessSpec of one of the package's nodes (``valvetrain_twin.ros.<module>``)."""
    argv = [sys.executable, "-m", f"valvetrain_twin.ros.{module}", "--ros-args"]
    if params_file is not None:
        argv += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        argv += ["-p", f"{k}:={ros_value(v)}"]
    return ProcessSpec(name, argv, required=required)


#: the ROS_DOMAIN_IDs that map to valid UDP ports on Linux (ROS 2 docs, "The ROS_DOMAIN_ID"): 0-101
#: and 215-232 (the ephemeral-port range lies between)
DOMAIN_RANGES = ((0, 101), (215, 232))


def check_domain_id(domain_id: Any) -> int:
    """``--domain-id``: an integer in one of :data:`DOMAIN_RANGES`; InputError otherwise."""
    from .errors import InputError

    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not any(
            lo <= domain_id <= hi for lo, hi in DOMAIN_RANGES):
        raise InputError(f"--domain-id {domain_id!r}: a ROS_DOMAIN_ID must be an integer in 0-101 or 215-232",
                         "leave --domain-id out for a free random one")
    return int(domain_id)


def nodes_in_domain(domain_id: int, seconds: float = 1.0) -> list[str]:
    """Names of the ROS nodes on this host in ``domain_id`` (localhost discovery, ``seconds`` of it)."""
    import rclpy
    from rclpy.context import Context

    from .ros.common import use_twin_dds_profile

    saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    use_twin_dds_profile()
    ctx = Context()
    try:
        # no log file: the run's ROS_LOG_DIR is not chosen yet, and HOME stays untouched
        rclpy.init(args=["twin_demo_probe", "--ros-args", "--disable-external-lib-logs"], context=ctx,
                   domain_id=int(domain_id))
        node = rclpy.create_node("twin_demo_probe", context=ctx)
        try:
            end = time.monotonic() + seconds
            names: set[str] = set()
            while time.monotonic() < end:
                time.sleep(0.1)
                names.update(n for n in node.get_node_names() if n != "twin_demo_probe")
            return sorted(names)
        finally:
            node.destroy_node()
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)
        if saved is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved


def pick_free_domain(probe=nodes_in_domain, tries: int = 5, printer=print) -> int:
    """A random ROS_DOMAIN_ID in 1-100 with no node on this host (``probe``: domain -> node names); after
    ``tries`` busy ones, the last one with a warning."""
    rng = random.SystemRandom()
    d = rng.randint(1, 100)
    for _ in range(tries):
        busy = probe(d)
        if not busy:
            return d
        printer(f"demo: domain {d} is in use on this host ({', '.join(busy[:4])}); choosing another")
        d = rng.randint(1, 100)
    printer(f"demo: warning: no free domain found in {tries} tries; using {d}")
    return d


def ros_value(v: Any) -> str:
    """A ``-p name:=value`` literal (doubles always with a decimal point, lists as YAML)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        r = repr(float(v))
        return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(json.dumps(x) if isinstance(x, str) else ros_value(x) for x in v) + "]"
    if isinstance(v, str):
        if not v:
            return "''"
        import yaml

        try:   # the value is read as YAML: a string that reads as a number, bool or list is quoted
            plain = isinstance(yaml.safe_load(v), str) and v == v.strip()
        except yaml.YAMLError:
            plain = False
        return v if plain else json.dumps(v)
    return str(v)


#: the valvetrain config of the current demo run (``--config`` / ``--set``); None = the shipped one.
#: ``demo --camshaft``: ``camshaft`` the checked :class:`~valvetrain_twin.live_camshaft.CamshaftConfig`
#: (``--set`` then applies to the camshaft document)
_RUN_CONFIG: dict[str, Any] = {"path": None, "overrides": (), "camshaft": None}

#: ``demo --camshaft`` defaults: the shipped 12-lobe layout at 1 cam° (coupling every sample) over a 20 s
#: sweep: every lobe floats and bounces. On the loaded 2-core machine it was measured on sim_node fell behind
#: the crank (no configuration measured kept up; the demo waits for it): docs/camshaft.md "The demo"
CAMSHAFT_SPACING_DEG = 1.0
CAMSHAFT_DURATION_S = 20.0


def default_camshaft_path() -> str:
    """The shipped camshaft layout (``config/camshaft/dmu_qsk19.yaml``)."""
    return str(default_config_path("camshaft/dmu_qsk19.yaml"))


def check_camshaft_config(path: str | None, overrides=(), spacing_deg: float = CAMSHAFT_SPACING_DEG):
    """Load and check the camshaft of ``demo --camshaft`` (the file, ``--set`` on its document, every lobe's
    valvetrain, the spacing) before any process starts, as sim_node will; ConfigError names the fault
    (the file, the lobe). Returns the :class:`~valvetrain_twin.live_camshaft.CamshaftConfig`."""
    from .live_camshaft import CamshaftConfig

    conf = CamshaftConfig(path or default_camshaft_path(), list(overrides or ()), spacing_deg, 0)
    _RUN_CONFIG.update(path=None, overrides=tuple(overrides or ()), camshaft=conf)
    return conf


def camshaft_speed_basis(derived: dict) -> dict:
    """Of a camshaft's ``valvetrain/derived`` (:meth:`CamshaftConfig.derived`), the lobe the demo's speeds
    are chosen for: the highest quasi-static separation speed, so that the default sweep passes every
    lobe's separation (its derived quantities, with ``lobe``)."""
    lobes = [lb for lb in derived.get("lobes") or [] if isinstance(lb, dict)]

    def qs(lb):
        v = lb.get("qs_separation_speed_rpm")
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else -math.inf

    return dict(max(lobes, key=qs)) if lobes else {}


def valvetrain_derived(valve: str = "exhaust") -> dict:
    """Derived quantities of the run's valvetrain (ROS-free), or {} when dynamics is unavailable; of the
    run's camshaft (``demo --camshaft``): sim_node's camshaft ``valvetrain/derived``."""
    if _RUN_CONFIG.get("camshaft") is not None:
        return _RUN_CONFIG["camshaft"].derived()
    try:
        from .config import load_config
        from .dynamics import derived_quantities, load_valvetrain

        data, _ = load_config(_RUN_CONFIG["path"], _RUN_CONFIG["overrides"])
        return dict(derived_quantities(load_valvetrain(data, valve=valve)))
    except Exception:  # noqa: BLE001 - the demo still runs; profile falls back to fixed speeds
        return {}


def check_run_config(config: str | None, overrides, valve: str = "exhaust") -> None:
    """Load and check ``--config`` / ``--set`` before any process starts (ConfigError names the fault)."""
    from .config import load_config
    from .dynamics import load_valvetrain

    data, path = load_config(config, overrides)
    load_valvetrain(data, valve=valve)
    _RUN_CONFIG.update(path=str(Path(path).resolve()), overrides=tuple(overrides or ()), camshaft=None)


def engine_speeds(valve: str = "exhaust") -> tuple[float, float, float]:
    """(idle, rated, overspeed) engine rpm of the run's config (or camshaft; fallback 700/2100/2300)."""
    try:
        from .config import load_config

        cam = _RUN_CONFIG.get("camshaft")
        eng = cam.engine() if cam is not None else \
            load_config(_RUN_CONFIG["path"], _RUN_CONFIG["overrides"])[0].get("engine", {})
        return (float(eng.get("idle_speed_rpm", 700.0)), float(eng.get("rated_speed_rpm", 2100.0)),
                float(eng.get("overspeed_rpm", 2300.0)))
    except Exception:  # noqa: BLE001
        return 700.0, 2100.0, 2300.0


def crank_params_for(profile: str, duration: float, derived: dict, trace: str | None = None) -> dict[str, Any]:
    """crank_publisher parameters of a demo profile (speeds from the engine config and the derived
    quantities, so that the default run passes float and a resonance; a camshaft's derived: those of
    the lobe of :func:`camshaft_speed_basis`).

    overspeed (default): sweep idle -> max(1.12 x overspeed, 1.1 x quasi-static separation speed)
    -> idle over ``duration``; ramp: the same speeds, up only; steps: idle, 1200, rated, overspeed,
    top; constant: rated speed; resonance: the engine speed in [idle, overspeed] where a cam
    harmonic k·ω meets the spring-surge frequency (or Ω), of such orders the one with the largest
    amplitude in the cam's acceleration spectrum; csv: the example trace (or ``trace``);
    faults: the overspeed sweep with noise, jitter, dropped messages, a stall, a jump back and NaNs.
    """
    idle, rated, over = engine_speeds()
    if derived.get("mode") == "camshaft":
        derived = camshaft_speed_basis(derived)
    qs = float(derived.get("qs_separation_speed_rpm", math.nan) or math.nan)
    top = max(1.12 * over, 1.1 * qs if math.isfinite(qs) else 0.0)
    top = float(min(top, 6000.0))
    p: dict[str, Any] = {"duration": float(duration)}
    if profile in ("overspeed", "faults"):
        p.update(profile="sweep", low_rpm=idle, high_rpm=top, period_s=float(duration), cycles=1)
        if profile == "faults":
            p.update(noise_deg=0.02, jitter_s=0.0002, drop_prob=0.01, stall_at_s=0.3 * duration, stall_s=0.5,
                     jump_at_s=0.6 * duration, jump_deg=-45.0, nan_at_s=0.8 * duration, nan_count=5)
    elif profile == "ramp":
        p.update(profile="ramp", low_rpm=idle, high_rpm=top, ramp_s=float(duration))
    elif profile == "steps":
        speeds = [idle, 1200.0, rated, over, top]
        p.update(profile="steps", steps_rpm=[float(s) for s in speeds], step_s=duration / len(speeds),
                 transition_s=min(0.5, 0.2 * duration / len(speeds)))
    elif profile == "constant":
        p.update(profile="constant", rpm=rated)
    elif profile == "resonance":
        p.update(profile="constant", rpm=resonance_rpm(derived, idle, over, amplitudes=cam_orders(
            derived.get("valve", "exhaust") if derived.get("lobe") else "exhaust")))
    elif profile == "csv":
        path = trace or str(default_config_path("speed_trace_example.csv"))
        p.update(profile="csv", csv_path=path)
    else:
        from .config import check_choice

        check_choice(profile, "--profile", PROFILES)
    return p


def resonance_rpm(derived: dict, lo_rpm: float, hi_rpm: float, kmax: int = 40,
                  amplitudes=None, min_fraction: float = 0.0) -> float:
    """Engine speed [rpm] in [lo, hi] at which a cam harmonic order k (1..kmax) hits the surge
    frequency (else Ω): engine rpm = CRANK_PER_CAM · 2π f / k / RPM.

    With ``amplitudes`` (cam-order amplitudes A_k, k = 1.., :mod:`valvetrain_twin.monitor.harmonics`)
    the order with the largest A_k among those with A_k >= ``min_fraction`` · max A is chosen (the
    resonance the monitor flags and that matters); without, the highest such speed."""
    rel = None
    if amplitudes is not None and len(amplitudes):
        top = max(amplitudes)
        rel = [a / top for a in amplitudes] if top > 0 else None
    for key, to_rad in (("surge_hz", 2 * math.pi), ("omega_n_rad_s", 1.0)):
        f = float(derived.get(key, 0.0) or 0.0) * to_rad
        if f <= 0:
            continue
        cands = [(k, CRANK_PER_CAM * f / k / RPM) for k in range(1, kmax + 1)]
        cands = [(k, r) for k, r in cands if lo_rpm <= r <= hi_rpm]
        if rel is not None:
            cands = [(k, r) for k, r in cands if k <= len(rel) and rel[k - 1] >= min_fraction]
            if cands:
                return float(max(cands, key=lambda kr: rel[kr[0] - 1])[1])
        elif cands:
            return float(cands[0][1])
    return float(hi_rpm)


def cam_orders(valve: str = "exhaust"):
    """Cam-order amplitudes of the shipped valve event (None when unavailable)."""
    try:
        from .monitor import cam_orders_from_derived

        return cam_orders_from_derived({"valve": valve})[0]
    except Exception:  # noqa: BLE001
        return None


# ------------------------------------------------------------------------------------- processes

class _Child:
    def __init__(self, spec: ProcessSpec, env: dict[str, str], out_dir: Path):
        self.spec = spec
        self.log_path = out_dir / f"{spec.name}.log"
        self.log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(spec.argv, env={**env, **spec.env}, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, grace: float = 8.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        rc = self.proc.wait()
        self.log.close()
        return rc

    def tail(self, n: int = 8) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def _module_available(mod: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(mod) is not None
    except (ImportError, ValueError):
        return False


# ------------------------------------------------------------------------------------- listener

class _Listener:
    """In-process node of the demo: collects events, diagnostics, derived, sample statistics.

    ``camshaft``: the camshaft stream (every lobe, ~2 MB/s a lobe at 1°) is not read here (the samples
    counts are sim_node's own); the top speed comes from ``valvetrain/joint_states`` (its ``camshaft``
    joint: drive angle and speed, 50 Hz)."""

    def __init__(self, out_dir: Path, camshaft: bool = False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float64MultiArray, String

        from .contract import CHANNEL_INDEX, DIAGNOSTICS_TOPIC
        from .ros.common import make_executor, qos_profile

        self.node = rclpy.create_node("twin_demo")
        self.events: list[dict] = []
        self.diag: dict[str, dict] = {}
        self.diag_worst: dict[str, str] = {}
        self.diag_seen: dict[str, int] = {}     # statuses heard per name
        self.derived: dict = {}
        self.monitor_params: dict = {}
        #: last monitor verdict before its input stopped (the run's final verdict; STALE after the crank
        #: stopped is expected and reported separately)
        self.diag_final: dict[str, dict] = {}
        self.diag_worst_msg: dict[str, dict] = {}
        self.samples = 0
        self.blocks = 0
        self.backwards = 0
        self.max_speed = 0.0
        self._last_angle = -math.inf
        self._i_angle = CHANNEL_INDEX["cam_angle"]
        self._i_speed = CHANNEL_INDEX["cam_speed"]
        self._events_file = open(out_dir / "events.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        n = self.node
        n.create_subscription(String, "valvetrain/events", self._on_event, qos_profile("events"))
        n.create_subscription(String, "valvetrain/derived", self._on_derived, qos_profile("latched"))
        n.create_subscription(String, "valvetrain/monitor_params", self._on_params, qos_profile("latched"))
        n.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diag, qos_profile("diagnostics"))
        self.camshaft = bool(camshaft)
        if self.camshaft:
            from sensor_msgs.msg import JointState

            n.create_subscription(JointState, "valvetrain/joint_states", self._on_joint_states, qos_profile("sensor"))
        else:
            n.create_subscription(Float64MultiArray, "valvetrain/samples", self._on_samples, qos_profile("samples"))
        self.executor = make_executor()
        self.executor.add_node(n)

    def _on_event(self, msg) -> None:
        try:
            ev = json.loads(msg.data)
        except ValueError:
            ev = {"kind": "unparsed", "text": msg.data}
        self.events.append(ev)
        self._events_file.write(json.dumps(ev) + "\n")
        self._events_file.flush()

    def _on_derived(self, msg) -> None:
        try:
            self.derived = json.loads(msg.data)
        except ValueError:
            pass

    def _on_params(self, msg) -> None:
        try:
            self.monitor_params = json.loads(msg.data)
        except ValueError:
            pass

    def _on_diag(self, msg) -> None:
        from .analysis.findings import verdict_rank
        from .ros.common import level_name

        for st in msg.status:
            lvl = level_name(st.level)
            self.diag[st.name] = {"level": lvl, "message": st.message,
                                  "values": {kv.key: kv.value for kv in st.values}}
            self.diag_seen[st.name] = self.diag_seen.get(st.name, 0) + 1
            if lvl != "STALE":
                self.diag_final[st.name] = {"level": lvl, "message": st.message}
            worst = self.diag_worst.get(st.name, "OK")
            prev = self.diag_worst_msg.get(st.name)
            if lvl != "STALE" and (prev is None or verdict_rank(lvl, st.message) > verdict_rank(prev["level"], prev["message"])):
                self.diag_worst[st.name] = lvl
                self.diag_worst_msg[st.name] = {"level": lvl, "message": st.message}
            else:
                self.diag_worst.setdefault(st.name, worst)

    def _on_samples(self, msg) -> None:
        import numpy as np

        d = msg.layout.dim
        if len(d) != 2 or not d[0].size:
            return
        a = np.frombuffer(msg.data, dtype=np.float64).reshape(d[0].size, d[1].size)
        ang = a[:, self._i_angle]
        if ang[0] <= self._last_angle or np.any(np.diff(ang) <= 0):
            self.backwards += 1
        self._last_angle = float(ang[-1])
        self.samples += len(a)
        self.blocks += 1
        self.max_speed = max(self.max_speed, float(np.max(a[:, self._i_speed])))

    def dynamics(self) -> dict:
        """sim_node's latest ``sim_node: dynamics`` key-values (its counts, ``input_lag_ms``, ...)."""
        for name, st in self.diag.items():
            if name.endswith("sim_node: dynamics"):
                return dict(st.get("values") or {})
        return {}

    def samples_so_far(self) -> int:
        """Samples this process read (single valve) or sim_node published a lobe (camshaft: not read here)."""
        if not self.camshaft:
            return self.samples
        try:
            return int(self.dynamics().get("samples_published", 0))
        except ValueError:
            return 0

    def _on_joint_states(self, msg) -> None:
        if "camshaft" in msg.name and len(msg.velocity) == len(msg.name):
            w = float(msg.velocity[list(msg.name).index("camshaft")])
            if math.isfinite(w):
                self.max_speed = max(self.max_speed, w)

    def spin(self, seconds: float) -> None:
        from .ros.common import spin_until

        spin_until(self.executor, timeout=seconds, period=0.02)

    def close(self) -> None:
        self._events_file.close()
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()


# ------------------------------------------------------------------------------------------- run

#: start-up: give up only after this long without any sign of progress (a new subscriber; a live node's
#: log grew or it used >= 20 % of a core over 5 s) [s]; report what is still missing every
#: STARTUP_REPORT_S; never wait longer than STARTUP_MAX_S
STARTUP_NO_PROGRESS_S = 60.0
STARTUP_REPORT_S = 10.0
STARTUP_MAX_S = 900.0


def _sim_node_params(params_file: Path) -> dict[str, Any]:
    """sim_node's ros__parameters in a params file ("/**" and "sim_node" sections; {} when unreadable)."""
    try:
        import yaml

        data = yaml.safe_load(Path(params_file).read_text(encoding="utf-8")) or {}
        out: dict[str, Any] = {}
        for key in ("/**", "sim_node", "/sim_node"):
            sec = data.get(key) if isinstance(data, dict) else None
            if isinstance(sec, dict) and isinstance(sec.get("ros__parameters"), dict):
                out.update(sec["ros__parameters"])
        return out
    except Exception:  # noqa: BLE001 - sim_node reports a bad params file itself
        return {}


def warm_up_kernels(params_file: Path, printer: Callable[[str], None] = print) -> dict | None:
    """Compile (first run) or load the numba kernels in this process before any node starts, so that
    the nodes load them from numba's on-disk cache instead of compiling at once (minutes on a busy
    2-core machine). A failure is reported, not raised: sim_node then compiles (or fails) itself."""
    try:
        from .dynamics.warmup import cache_dir, kernels_cached, warm_up
    except Exception as exc:  # noqa: BLE001 - e.g. numba missing: sim_node will say so
        printer(f"demo: dynamics kernels not warmed up ({exc})")
        return None
    sp = _sim_node_params(params_file)
    model = str(sp.get("model", "1dof"))
    cached = kernels_cached()
    cam = _RUN_CONFIG.get("camshaft")
    if cam is not None:   # the camshaft's coupled kernel and its lobes' kernels, as sim_node's warm-up
        from .live_camshaft import CamshaftStepper

        printer("demo: loading the camshaft's dynamics kernels (compiled on a first run) ...")
        t0 = time.perf_counter()
        try:
            CamshaftStepper(cam.camshaft).warm_up()
        except Exception as exc:  # noqa: BLE001
            printer(f"demo: kernel warm-up failed ({exc}); sim_node will compile them itself")
            return None
        r = {"seconds": time.perf_counter() - t0, "cache_dir": cache_dir()}
        printer(f"demo: camshaft kernels ready in {r['seconds']:.1f} s ({r['cache_dir']})")
        return r
    printer("demo: loading the dynamics kernels ..." if cached else
            "demo: compiling the dynamics kernels (first run only) ...")
    try:
        r = warm_up(models=(model,), config=_RUN_CONFIG["path"], overrides=_RUN_CONFIG["overrides"],
                    valve=str(sp.get("valve", "exhaust")))
    except Exception as exc:  # noqa: BLE001
        printer(f"demo: kernel warm-up failed ({exc}); sim_node will compile them itself")
        return None
    how = f"compiled ({r['compiled']} kernels)" if r["compiled"] else "loaded from the cache"
    printer(f"demo: dynamics kernels {how} in {r['seconds']:.1f} s ({r['cache_dir']})")
    return r


def run_demo(duration: float = 40.0, profile: str = "overspeed", out_dir: str | os.PathLike | None = None,
             time_scale: float = 1.0, domain_id: int | None = None, params_file: str | None = None,
             trace: str | None = None, extra: list[ProcessSpec] | None = None,
             printer: Callable[[str], None] = print, with_monitor: bool = True,
             config: str | None = None, overrides: list[str] | tuple[str, ...] = (),
             composed: bool = False, camshaft: str | None = None, spacing_deg: float | None = None) -> dict:
    """Run the twin end to end and return the summary (also written to ``out_dir/summary.json``).

    ``composed``: sim_node and monitor_node in one process (``twin_node``: the monitor gets the blocks
    by a direct call), instead of one process each.
    ``camshaft``: the whole camshaft of this camshaft file ('' = the shipped layout): sim_node with
    ``camshaft_config``, monitor_node with ``camshaft_mode``, ``overrides`` on the camshaft document;
    ``spacing_deg``: sim_node's sample spacing [cam °] (default: the params file's; with a camshaft
    :data:`CAMSHAFT_SPACING_DEG`).

    Raises :class:`~valvetrain_twin.errors.TwinError` when a node fails to start or dies early.
    """
    from .config import check_number
    from .sim_config import SPACING_RANGE_DEG

    check_number(duration, "--duration", lo=0.5, hi=86400.0, unit="s")
    check_number(time_scale, "--time-scale", lo=0.01, hi=100.0)
    if profile not in PROFILES:
        from .config import check_choice

        check_choice(profile, "--profile", PROFILES)
    _RUN_CONFIG.update(path=None, overrides=(), camshaft=None)
    if spacing_deg is not None:
        check_number(spacing_deg, "--spacing-deg", lo=SPACING_RANGE_DEG[0], hi=SPACING_RANGE_DEG[1], unit="cam deg")
    if camshaft is not None:   # the camshaft (file, lobes, --set) is refused here, before any folder or process
        if config:
            raise InputError("--config with --camshaft: the camshaft file names its valvetrain config "
                             "(base_config:)", "edit base_config in the camshaft file, or --set on its document "
                             "(--set camshaft.lobes.c5_exhaust.position_mm=930)")
        if spacing_deg is None:
            spacing_deg = CAMSHAFT_SPACING_DEG
        check_camshaft_config(camshaft, overrides, spacing_deg)
    elif config or overrides:  # a bad valvetrain is refused here, before any folder or process is made
        check_run_config(config, overrides)
    if domain_id is not None:
        check_domain_id(domain_id)
        busy = nodes_in_domain(int(domain_id))
        if busy:
            printer(f"demo: warning: domain {domain_id} already has node(s) on this host ({', '.join(busy[:6])}): "
                    "their messages on the twin's topics would mix with this run's")
    else:
        domain_id = pick_free_domain(printer=printer)
    if profile == "csv":  # a bad trace is refused here, before any folder or process is made
        from .config import check_engine_rpm
        from .crank_profile import from_csv

        tpath = trace or str(default_config_path("speed_trace_example.csv"))
        top_rpm = float(from_csv(tpath).speeds.max()) / RPM
        if top_rpm > 0:
            check_engine_rpm(top_rpm, f"speed trace {tpath!r}: engine_rpm", engine_speeds()[2])
    out = Path(out_dir) if out_dir else Path("runs") / time.strftime("demo_%Y%m%d_%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot create the folder ({exc.strerror})") from None
    params = Path(params_file) if params_file else default_config_path("twin.yaml")
    # compile / load the numba kernels here, once, before three node processes need them at once
    warm_up_kernels(params, printer)
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(int(domain_id)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)  # static peers would be contacted even with a LOCALHOST range
    # ROS file logs go to the run folder, not ~/.ros/log (unless the user chose ROS_LOG_DIR)
    env.setdefault("ROS_LOG_DIR", str((out / "ros_log").resolve()))
    derived = valvetrain_derived()
    cparams = crank_params_for(profile, duration, derived, trace)
    cparams.update(time_scale=float(time_scale), wait_timeout_s=30.0)
    cam_conf = _RUN_CONFIG.get("camshaft")
    ctx = DemoContext(duration=duration, profile=profile, time_scale=time_scale, out_dir=out,
                      domain_id=int(domain_id), env=env, params_file=params, crank_params=cparams,
                      derived=derived, camshaft=str(cam_conf.path) if cam_conf is not None else None,
                      samples_topic=CAMSHAFT_SAMPLES if cam_conf is not None else "valvetrain/samples")

    sim_params: dict[str, Any] = {}
    if _RUN_CONFIG["path"]:  # --config / --set reach sim_node as its config_file and set parameters
        sim_params["config_file"] = _RUN_CONFIG["path"]
        if _RUN_CONFIG["overrides"]:
            sim_params["set"] = list(_RUN_CONFIG["overrides"])
    # the monitor reads sim_node's config file (named on valvetrain/derived) for the cam spectrum
    mon_params: dict[str, Any] = ({"allowed_config_roots": [str(Path(_RUN_CONFIG["path"]).parent)]}
                                  if _RUN_CONFIG["path"] else {})
    if cam_conf is not None:   # the whole camshaft: --set on its document; the lobes' valvetrain config for the monitor
        sim_params["camshaft_config"] = str(Path(cam_conf.path).resolve())
        if _RUN_CONFIG["overrides"]:
            sim_params["set"] = list(_RUN_CONFIG["overrides"])
        mon_params = {"camshaft_mode": True, "allowed_config_roots": sorted(
            {str(Path(cam_conf.path).resolve().parent), str(Path(cam_conf.base_config).parent)})}
    if spacing_deg is not None:
        sim_params["spacing_deg"] = float(spacing_deg)
    monitor = with_monitor and _module_available("valvetrain_twin.ros.monitor_node")
    composed = ctx.composed = bool(composed and monitor)
    extra_specs = [spec for f in EXTRA_PROCESSES for spec in (f(ctx) or [])]   # may add to ctx.twin_*
    if composed:     # both nodes in one process; -p values reach both (each takes the ones it declares)
        twin = node_spec("twin_node", "twin_node", params, {**sim_params, **mon_params, **ctx.twin_params})
        twin.argv[3:3] = ctx.twin_args          # after `-m valvetrain_twin.ros.twin_node`, before --ros-args
        specs = [twin]
    else:
        specs = [node_spec("sim_node", "sim_node", params, sim_params)]
    if monitor and not composed:
        specs.append(node_spec("monitor_node", "monitor_node", params, mon_params))
    elif with_monitor and not monitor:   # (composed: the monitor runs inside twin_node)
        printer("demo: monitor_node is not available in this build; running crank -> sim only")
    specs.extend(extra_specs)
    specs.extend(extra or [])

    # this process joins the same isolated domain (read by rclpy.init)
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR")}
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_LOG_DIR"] = env["ROS_LOG_DIR"]
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from .ros.common import Shutdown, use_twin_dds_profile

    stop = Shutdown().install()
    use_twin_dds_profile()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    children: list[_Child] = []
    listener = None
    codes: dict[str, int] = {}
    t_start = time.monotonic()
    interrupted = False
    caught_up: dict = {}
    try:
        listener = _Listener(out, camshaft=cam_conf is not None)
        printer(f"demo: domain {domain_id}, profile {profile} ({cparams.get('profile')}), "
                f"{duration:g} s at time scale {time_scale:g}, output {out}"
                + ("; sim_node and monitor_node in one process (twin_node)" if composed else "")
                + (f"; the whole camshaft: {cam_conf.camshaft.n_lobes} lobes of {cam_conf.path} at {sim_params['spacing_deg']:g} cam deg" if cam_conf is not None else ""))
        for s in specs:
            children.append(_Child(s, env, out))

        def check_children(phase: str) -> None:
            for c in children:
                if c.spec.required and not c.alive():
                    raise TwinError(f"demo: {c.spec.name} exited with code {c.proc.returncode} while {phase}; "
                                    f"its log {c.log_path} ends with:\n{c.tail()}")

        # wait until sim_node listens to the crank and the monitor (if any) to the samples
        # samples: this listener + monitor; crank_angle: sim; + what extra processes wait for
        # the crank's topic: one reading a message (crank_angle) or several (crank_readings)
        crank_topic = "crank_readings" if int(cparams.get("readings_per_message", 1) or 1) > 1 else "crank_angle"
        # (the camshaft stream is not read by this process: a third reader of ~2 MB/s a lobe on 2 cores)
        samples_topic = ctx.samples_topic
        expected: dict[str, list[str]] = {
            samples_topic: ([] if cam_conf is not None else ["twin_demo"])
            + (["monitor_node"] if monitor and not composed else []),
            crank_topic: ["sim_node"]}     # the monitor reads the speed from the samples (crank_status off)
        for s in specs:
            for topic in s.waits_for:
                expected.setdefault(topic, []).append(s.name)
        need = {t: len(names) for t, names in expected.items()}
        absent: dict[str, list[str]] = {}   # process (node) name -> topics it is not yet subscribed to

        def missing() -> list[str]:
            absent.clear()
            n = listener.node
            # sim_node's own count of the readers matched with its samples publisher (the graph above can
            # show the recorder's subscription before sim_node's writer has matched it: a run under load lost
            # its first 258 blocks so); absent in sim_node's diagnostics = not known, not waited for
            dyn = listener.diag.get("sim_node: dynamics", {}).get("values", {})
            matched = dyn.get("samples_subscribers")
            if matched is not None and matched.isdigit() and int(matched) < need[samples_topic]:
                absent.setdefault("sim_node", []).append(
                    f"{samples_topic} matched ({matched} of {need[samples_topic]} readers)")
            elif matched is None and "sim_node: dynamics" not in listener.diag:
                absent.setdefault("sim_node", []).append("its first diagnostics")
            for topic, names in expected.items():
                have = n.count_subscribers(topic)
                if have >= len(names):
                    continue
                present = {i.node_name for i in n.get_subscriptions_info_by_topic(topic)}
                for name in [x for x in names if x not in present] or names:
                    absent.setdefault(name, []).append(topic)
            return [f"{name} -> {', '.join(ts)}" for name, ts in absent.items()]

        log_sizes: dict[str, int] = {}
        busy = BusyWatch()

        def progressed() -> bool:   # a live child's log grew, or it is busy (importing, compiling)
            moved = False
            for c in children:
                try:
                    size = c.log_path.stat().st_size
                except OSError:
                    size = log_sizes.get(c.spec.name, 0)
                if c.alive() and (size > log_sizes.get(c.spec.name, 0) or busy(c.proc.pid)):
                    moved = True
                log_sizes[c.spec.name] = size
            return moved

        def step() -> None:
            listener.spin(0.2)
            check_children("starting")

        ready = wait_ready(
            missing, progressed, timeout_without_progress=STARTUP_NO_PROGRESS_S, max_wait=STARTUP_MAX_S,
            step=step, stop=lambda: stop.requested, report_every=STARTUP_REPORT_S,
            report=lambda miss, waited, idle: printer(
                f"demo: {waited:.0f} s, waiting for subscribers: {'; '.join(miss)}"
                + (f" (no progress for {idle:.0f} s)" if idle >= STARTUP_REPORT_S else "")))
        if ready.timed_out and not stop.requested:
            why = (f"{ready.idle:.0f} s without progress: no new subscriber, no log output, no CPU use"
                   if ready.idle >= STARTUP_NO_PROGRESS_S else f"still starting at the {STARTUP_MAX_S:.0f} s limit")
            logs = []
            for c in children:
                if c.spec.name in absent or (c.spec.name == "twin_node" and "sim_node" in absent):
                    tail = c.tail()
                    logs.append(f"{c.spec.name}'s log {c.log_path} " + (f"ends with:\n{tail}" if tail else "is empty"))
            raise TwinError(f"demo: {', '.join(absent) or 'the nodes'} not up after {ready.waited:.0f} s ({why}); "
                            f"missing subscribers: {'; '.join(ready.missing)}" + ("\n" + "\n".join(logs) if logs else ""),
                            f"see the logs in {out}")
        # the crank's profile clock starts once its subscribers (sim_node, the recorder) are matched to
        # it: otherwise the first seconds of the profile can be lost to discovery
        cparams["wait_for_subscribers"] = need[crank_topic]
        crank = _Child(node_spec("crank_publisher", "crank_publisher", params, cparams, required=False), env, out)
        children.append(crank)
        wall = duration / time_scale
        printer(f"demo: nodes up after {time.monotonic() - t_start:.1f} s; crank running for {wall:.0f} s ...")
        deadline = time.monotonic() + wall + 60.0
        next_report = time.monotonic() + 10.0
        while crank.alive() and time.monotonic() < deadline and not stop.requested:
            listener.spin(0.2)
            check_children("running")
            if time.monotonic() >= next_report:
                next_report += 10.0
                lag = listener.dynamics().get("input_lag_ms")
                printer(f"demo: {listener.samples_so_far()} samples{' a lobe' if listener.camshaft else ''}, "
                        f"{len(listener.events)} events so far, "
                        f"cam speed up to {listener.max_speed * CRANK_PER_CAM / RPM:.0f} engine rpm"
                        + (f"; sim_node {lag} ms behind the crank" if listener.camshaft and lag else ""))
        interrupted = stop.requested
        if not crank.alive() and crank.proc.returncode != 0 and not interrupted:
            raise TwinError(f"demo: crank_publisher exited with code {crank.proc.returncode}; its log "
                            f"{crank.log_path} ends with:\n{crank.tail()}")
        if crank.alive() and not interrupted:
            printer("demo: crank_publisher overran its duration; stopping it")
        listener.spin(1.5)  # last blocks, events and diagnostics
        if not interrupted:
            caught_up = _wait_catch_up(listener, printer, stop, lambda: check_children("catching up"))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        # the producers first (the crank, then sim and monitor: their last blocks, events and diagnostics
        # at shutdown), the processes that record them (waits_for: the recorder) last, so they keep all
        heard_last = False

        def hear_last() -> None:   # the final diagnostics the producers publish as they stop (their counts)
            if listener is not None and not interrupted:
                try:
                    listener.spin(0.5)
                except Exception:  # noqa: BLE001 - best effort: the summary then has the last periodic counts
                    pass

        for c in sorted(reversed(children), key=lambda c: bool(c.spec.waits_for)):
            if c.spec.waits_for and not heard_last:
                hear_last()
                heard_last = True
            codes[c.spec.name] = c.stop()
        if not heard_last:
            hear_last()
        summary = _summary(ctx, listener, codes, time.monotonic() - t_start, interrupted)
        summary["catch_up"] = caught_up
        if listener is not None:
            listener.close()
        try:
            rclpy.shutdown()
        except Exception:  # noqa: BLE001
            pass
        stop.restore()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    extras = {}
    for hook in POST_RUN_HOOKS:
        try:
            r = hook(ctx, summary)
        except TwinError as exc:
            r = {"error": str(exc)}
        if r:
            extras.update(r)
    if extras:
        summary["extras"] = extras
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    printer(format_summary(summary))
    failed = {k: v for k, v in codes.items() if v not in (0, -signal.SIGINT, 130)}
    if failed and not interrupted:
        raise TwinError(f"demo: node(s) ended with an error: {failed}", f"see the logs in {out}")
    return summary


#: after the crank stopped: sim_node reporting more than this behind its input is waited for [ms] ...
CATCH_UP_LAG_MS = 250.0
#: ... for at most this long [s wall] (it takes the readings still queued for it, then reports no input)
CATCH_UP_MAX_S = 60.0


def _lag_ms(dyn: dict) -> float:
    try:
        return float(dyn.get("input_lag_ms"))
    except (TypeError, ValueError):   # "n/a": no reading taken in its last diagnostics period
        return math.nan


def _wait_catch_up(listener: _Listener, printer, stop, check) -> dict:
    """After the crank stopped: a sim_node still behind its input (its ``input_lag_ms`` above
    :data:`CATCH_UP_LAG_MS`) is given up to :data:`CATCH_UP_MAX_S` to take the readings queued for it,
    until it reports a period without input (``n/a``) or its sample count stops growing over 3 of its
    diagnostics, so that the run is simulated to its end before the nodes are stopped. Returns
    ``{"lag_ms": at the crank's end, "waited_s": ..., "caught_up": bool}`` ({} when nothing was behind)."""
    dyn = listener.dynamics()
    lag = _lag_ms(dyn)
    if not (lag > CATCH_UP_LAG_MS):
        return {}
    printer(f"demo: sim_node is {lag / 1e3:.1f} s behind the crank; waiting for it to take the rest of its input ...")
    key = next((k for k in listener.diag if k.endswith("sim_node: dynamics")), "sim_node: dynamics")
    t0 = time.monotonic()
    seen, last, still, done = listener.diag_seen.get(key, 0), listener.samples_so_far(), 0, False
    while time.monotonic() - t0 < CATCH_UP_MAX_S and not stop.requested:
        listener.spin(0.5)
        check()
        if listener.diag_seen.get(key, 0) == seen:
            continue
        seen = listener.diag_seen.get(key, 0)
        n = listener.samples_so_far()
        still = still + 1 if n == last else 0
        last = n
        if not math.isfinite(_lag_ms(listener.dynamics())) or still >= 3:
            done = True
            break
    listener.spin(0.5)
    waited = time.monotonic() - t0
    printer(f"demo: sim_node {'caught up' if done else 'still behind'} after {waited:.1f} s")
    return {"lag_ms": lag, "waited_s": round(waited, 1), "caught_up": done}


def _summary(ctx: DemoContext, listener: _Listener | None, codes: dict, wall: float, interrupted: bool) -> dict:
    kinds: dict[str, int] = {}
    for ev in (listener.events if listener else []):
        k = str(ev.get("kind", ev.get("type", "event")))
        kinds[k] = kinds.get(k, 0) + 1
    return {
        "profile": ctx.profile, "crank_params": ctx.crank_params, "duration_s": ctx.duration,
        "time_scale": ctx.time_scale, "domain_id": ctx.domain_id, "out_dir": str(ctx.out_dir),
        "wall_s": round(wall, 2), "interrupted": interrupted, "exit_codes": codes,
        "derived": (listener.derived if listener and listener.derived else ctx.derived),
        "samples": listener.samples if listener else 0, "blocks": listener.blocks if listener else 0,
        **(_published_stream(listener) if ctx.camshaft else {}),
        "blocks_out_of_order": listener.backwards if listener else 0,
        "max_engine_rpm": (listener.max_speed * CRANK_PER_CAM / RPM) if listener else 0.0,
        "event_counts": kinds, "events": listener.events if listener else [],
        "diagnostics": listener.diag if listener else {}, "diagnostics_worst": listener.diag_worst if listener else {},
        "diagnostics_final": listener.diag_final if listener else {},
        "diagnostics_worst_status": listener.diag_worst_msg if listener else {},
        "monitor_params": listener.monitor_params if listener else {},
        # what the publishers say they published (their own diagnostics, heard live) against what this
        # process heard; the recorder's bag is compared with the same counts (demo_hooks.py)
        "published": _published(listener),
        "heard_live": {"samples": listener.samples if listener and not ctx.camshaft else None,
                       "blocks": listener.blocks if listener and not ctx.camshaft else None,
                       "events": sum(1 for e in (listener.events if listener else []) if e.get("kind") != "restart"),
                       "restarts": sum(1 for e in (listener.events if listener else []) if e.get("kind") == "restart")},
        "crank_output": _crank_output(listener),
        **({"camshaft": _camshaft_summary(ctx, listener)} if ctx.camshaft else {}),
    }


def _camshaft_summary(ctx: DemoContext, listener: _Listener | None) -> dict:
    """``demo --camshaft``: the lobes (sim_node's ``valvetrain/derived``), the monitor's events heard per
    lobe by kind, sim_node's input lag (its own measure: how far behind the crank it ran) and whether the
    camshaft stream was read by this process (no: the samples counts are sim_node's)."""
    d = (listener.derived if listener and listener.derived.get("mode") == "camshaft" else ctx.derived) or {}
    names = list(d.get("lobe_names") or [lb.get("lobe") for lb in d.get("lobes") or []])
    per: dict[str, dict[str, int]] = {n: {} for n in names}
    for ev in (listener.events if listener else []):
        if ev.get("lobe") is not None and ev.get("kind") != "restart":
            k = per.setdefault(str(ev["lobe"]), {})
            k[str(ev.get("kind"))] = k.get(str(ev.get("kind")), 0) + 1
    dyn = listener.dynamics() if listener else {}

    def ms(key):
        try:
            return float(dyn[key])
        except (KeyError, ValueError):
            return None

    return {"config": ctx.camshaft, "lobes": names, "spacing_deg": d.get("spacing_deg"),
            "coupling_samples": d.get("coupling_samples"), "shaft_eigenfrequencies_hz": d.get("shaft_eigenfrequencies_hz"),
            "live_events_by_lobe": per, "input_lag_last_ms": ms("input_lag_ms"),
            "input_lag_worst_ms": ms("input_lag_worst_ms"), "stream_read_by_demo": False}


def _published_stream(listener) -> dict:
    """Camshaft mode: this process does not read the stream; its samples (a lobe) and blocks are sim_node's
    own counts (``heard_live`` has none)."""
    pub = _published(listener)
    return {"samples": int(pub.get("samples") or 0), "blocks": int(pub.get("blocks") or 0),
            "samples_counted_by": "sim_node"}


def _published(listener) -> dict:
    from .analysis.bag_analysis import publisher_counts

    return publisher_counts(listener.diag) if listener else {}


def _crank_output(listener) -> dict:
    """crank_publisher's last ``crank_publisher: output`` key-values (its counts and achieved rate)."""
    for name, st in ((listener.diag if listener else {}) or {}).items():
        if name.endswith("crank_publisher: output"):
            return dict(st.get("values") or {})
    return {}


def _publication_lines(s: dict) -> list[str]:
    """What was published against what this process heard live (and the crank's achieved rate)."""
    pub, heard, co = s.get("published") or {}, s.get("heard_live") or {}, s.get("crank_output") or {}
    lines = []
    if co:
        try:
            lines.append(f"crank: {int(co['published']):,} readings published, achieved {float(co['achieved_rate_hz']):.1f} Hz "
                         f"of {float(co['rate_hz']):g} Hz (stamp and angle of the same instant, on the "
                         f"{float(co['stamp_period_s']) * 1e3:g} ms grid); {int(co.get('late_readings', 0)):,} published late "
                         f"(the latest {float(co.get('late_max_ms', 0)):.0f} ms), {int(co.get('skipped_late', 0)):,} skipped")
        except (KeyError, ValueError, TypeError):
            pass
    short = [f"{what} {heard[k]:,} of {int(pub[k]):,}" for k, what in
             (("blocks", "sample blocks"), ("events", "monitor events"))
             if pub.get(k) is not None and heard.get(k) is not None and heard[k] < pub[k]]
    if short:
        lines.append("this process heard live only " + ", ".join(short) + " published")
    return lines


def _camshaft_head(s: dict) -> list[str]:
    """``demo --camshaft``: the camshaft run and how far sim_node ran behind the crank (its own measure)."""
    c = s.get("camshaft") or {}
    eig = c.get("shaft_eigenfrequencies_hz") or []
    head = (f"camshaft: {len(c.get('lobes') or [])} lobes of {c.get('config')}"
            + (f", spacing {c['spacing_deg']:g} cam°" if c.get("spacing_deg") else "")
            + (f", coupling every {c['coupling_samples']} sample(s)" if c.get("coupling_samples") else "")
            + (f", shaft torsion modes {', '.join(f'{f:.0f}' for f in eig[:3])} Hz" if eig else ""))
    lag = c.get("input_lag_worst_ms")
    L = [head]
    if lag is not None:
        L.append(f"sim_node: at most {lag:.0f} ms behind the crank input (input_lag_worst_ms"
                 + (f"; {c['input_lag_last_ms']:.0f} ms at the end" if c.get("input_lag_last_ms") is not None else "")
                 + ")" + ("" if lag <= 500.0 else ": the machine was too busy for this camshaft; a speed sweep "
                          "costs most (new speed bins), --profile constant or resonance least (docs/camshaft.md)"))
    return L


def _camshaft_lobe_lines(s: dict) -> list[str]:
    """Per lobe, named with its cylinder and valvetrain: the monitor's verdict (worst and final), what it
    found live (the events this process heard) and what ``analyze`` of the bag found offline."""
    from .analysis.camshaft_analysis import lobe_identity, lobe_label
    from .analysis.findings import brief_line

    c = s.get("camshaft") or {}
    infos = {lb.get("lobe"): lb for lb in ((s.get("derived") or {}).get("lobes") or []) if isinstance(lb, dict)}
    off = (s.get("extras") or {}).get("lobes") or {}
    finals, worsts = s.get("diagnostics_final") or {}, s.get("diagnostics_worst_status") or {}
    L = ["per lobe: the monitor live | analyze of the bag offline (full per lobe text: analysis/summary.txt)"]
    for name in c.get("lobes") or []:
        ev = [e for e in s.get("events") or [] if e.get("lobe") == name and e.get("kind") != "restart"]
        key = next((k for k in finals if k.endswith(f": {name}")), None)
        fin, wst = finals.get(key) if key else None, worsts.get(key) if key else None
        verdict = ""
        if fin or wst:    # the levels; the worst with its message (the lobe's name cut off its front)
            wmsg = str((wst or {}).get("message", "")).removeprefix(f"{name}: ")
            verdict = (f": worst {(wst or {}).get('level', 'n/a')}"
                       + (f" ({wmsg[:60]}{'...' if len(wmsg) > 60 else ''})" if wmsg and (wst or {}).get("level") != "OK" else "")
                       + f", final {(fin or {}).get('level', 'n/a')}")
        o = off.get(name)
        if o is not None:
            ok = o.get("offline_events") or {}
            off_txt = (", ".join(f"{k} {n}" for k, n in sorted(ok.items())) or "none") + (
                f"; {o['matched']} of the {o['live']} live event(s) found again" if o.get("live") else "")
            if o.get("separation_speed_rpm"):
                off_txt += f"; separation (float) speed ~{o['separation_speed_rpm']:.0f} rpm"
        else:
            off_txt = "not analysed"
        L.append(f"  {lobe_label(lobe_identity(name, infos.get(name)))}{verdict}")
        if not ev and (o is None or not o.get("offline_events")):
            L[-1] += f"; no event live{', none offline' if o is not None else ''}"
            continue
        L.append(f"      live:    {brief_line(ev)}")
        L.append(f"      offline: {off_txt}")
    return L


def format_summary(s: dict) -> str:
    """The demo's report: the run, the monitor's findings grouped by kind (shared with ``analyze``:
    :mod:`valvetrain_twin.analysis.findings`), the verdicts and where the files are."""
    from .analysis.findings import findings_lines, valvetrain_line, verdict_lines

    d = s.get("derived") or {}
    mp = s.get("monitor_params") or {}
    cp = s.get("crank_params") or {}
    cam = s.get("camshaft")
    lines = ["", "== valvetrain twin demo: the whole camshaft ==" if cam else "== valvetrain twin demo =="]
    lines += _camshaft_head(s) if cam else valvetrain_line(d)
    prof = s["profile"]
    if cp.get("profile") == "sweep":
        prof += f" (sweep {cp['low_rpm']:.0f} → {cp['high_rpm']:.0f} → {cp['low_rpm']:.0f} rpm)"
    elif cp.get("profile") == "constant":
        prof += f" ({cp['rpm']:.0f} rpm)"
    lines.append(f"run: profile {prof}, {s['duration_s']:g} s in {s['wall_s']:.1f} s wall; {s['samples']:,} samples "
                 + ("a lobe " if cam else "")
                 + f"in {s['blocks']:,} blocks" + (" (sim_node's counts)" if cam else "")
                 + f", top {s['max_engine_rpm']:.0f} rpm"
                 + (f"; {s['blocks_out_of_order']} cam-angle discontinuities (sim_node resynchronised)"
                    if s["blocks_out_of_order"] else ""))
    lines += _publication_lines(s)
    ev = s.get("events") or []
    verdicts = {k: n for k, n in sorted(s["event_counts"].items()) if k != "restart"}
    n_ver = sum(verdicts.values())
    lobes_with = sum(1 for k in ((cam or {}).get("live_events_by_lobe") or {}).values() if k)
    lines.append(f"monitor: {n_ver} event(s)" + (f" in {lobes_with} of {len(cam.get('lobes') or [])} lobes" if cam else "")
                 + (": " + ", ".join(f"{k} {n}" for k, n in verdicts.items()) if n_ver else ""))
    if cam:
        lines += _camshaft_lobe_lines(s)
    else:
        lines += ["  " + x for x in findings_lines(ev, d, mp.get("params"), s.get("max_engine_rpm", math.nan))]
    lobe_status = {f": {n}" for n in ((cam or {}).get("lobes") or [])}
    mon = [n for n in (s.get("diagnostics") or {}) if "valvetrain monitor" in n
           or (cam and n.endswith(": camshaft") and "sim_node" not in n)]
    for name in mon:
        final = (s.get("diagnostics_final") or {}).get(name)
        worst = (s.get("diagnostics_worst_status") or {}).get(name)
        lines += verdict_lines(final, worst, "verdict")
        if (s["diagnostics"][name] or {}).get("level") == "STALE":
            lines.append("         (then STALE: no samples after the crank stopped, as expected)")
    for name, st in sorted((s.get("diagnostics") or {}).items()):
        if name in mon or any(name.endswith(x) for x in lobe_status):   # a lobe's verdict: in its lines above
            continue
        # other statuses (sim_node's) only when they were WARN/ERROR during the run (STALE at the end is expected)
        worst = (s.get("diagnostics_worst") or {}).get(name, "")
        if worst in ("WARN", "ERROR") or st["level"] in ("WARN", "ERROR"):
            fin = (s.get("diagnostics_final") or {}).get(name) or st
            wmsg = ((s.get("diagnostics_worst_status") or {}).get(name) or {}).get("message", "")
            lines.append(f"{name}: worst {worst or st['level']}"
                         + (f" ({wmsg[:100]})" if wmsg and wmsg != fin["message"] else "")
                         + f", last {fin['level']} ({fin['message'][:80]})")
    x = s.get("extras") or {}
    lines += list(x.get("recording_lines") or [])
    if "live_events_found_offline" in x:
        sep = x.get("separation_speed_rpm")
        found, _, live = str(x["live_events_found_offline"]).partition("/")
        pub_ev = (s.get("published") or {}).get("events")
        if pub_ev is not None and live.isdigit() and pub_ev < int(live):
            pub_ev = None       # the monitor's last count heard came before its last events
        in_bag = x.get("live_events_in_bag")
        lines.append(f"offline: analyze of the bag ({x.get('monitor_config', '?')} monitor settings"
                     + (", per lobe" if cam else "") + f") found {found} of the "
                     f"{pub_ev if pub_ev is not None else live} events the monitor published live (heard live {live}"
                     + (f", in the bag {in_bag}" if in_bag is not None else "") + ")"
                     + (f"; separation (float) speed ~{sep:.0f} rpm" if sep else ""))
    for key in ("bag_error", "error"):
        if x.get(key):
            lines.append(f"{key.replace('_', ' ')}: {x[key]}")
    if x.get("rrd_verify") not in (None, "ok"):
        lines.append(f"rerun rrd verify: {x['rrd_verify']}")
    out = s["out_dir"]
    lines.append(f"files: run folder {out} (summary.json, <node>.log)")
    lines.append(f"  {'events:':<9} {Path(out) / 'events.jsonl'}")
    for key, label in (("bag", "bag"), ("rrd", "Rerun"), ("analysis", "analysis")):
        if x.get(key):
            lines.append(f"  {label + ':':<9} {x[key]}")
    if s.get("interrupted"):
        lines.append("(interrupted)")
    return "\n".join(lines)
