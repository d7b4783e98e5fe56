"""``monitor_node``: valve float, valve bounce and spring resonance from the sample stream (and, in bench
mode, the model beside a measured stream: ``bench_config_file``, docs/bench_data.md).

A thin adapter over :class:`valvetrain_twin.monitor.StreamMonitor` (the same code runs offline over
bags). Topics (names relative but ``/diagnostics``, QoS keys of :data:`valvetrain_twin.contract.QOS`):

* subscribes ``valvetrain/samples`` (``std_msgs/Float64MultiArray`` blocks, QoS ``samples``), the
  latched ``valvetrain/derived`` (``std_msgs/String`` JSON: ``omega_n_rad_s``, ``surge_hz``, ...) and, with ``crank_status``
  (off by default: a callback per crank message for two status values), ``crank_angle``;
* publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, one status named
  ``<node>: valvetrain monitor``) every ``diagnostics_period_s`` (1 s) and at once when the level
  changes (OK / WARN / ERROR / STALE; STALE when no block arrived for ``stale_timeout_s``), and
  each event once as JSON on ``valvetrain/events`` (``std_msgs/String``, QoS ``events``: reliable,
  transient local, so a late subscriber still gets the last 100). Each event is logged once (at most
  ``max_event_logs_per_s`` one by one, the rest counted in one line per second);
* latches its effective configuration as JSON on ``valvetrain/monitor_params`` (``std_msgs/String``,
  QoS ``latched``: ``StreamMonitor.effective()`` = parameters in edge units, Ω and surge in use, the
  cam-order amplitudes) at start, when the derived quantities arrive and on every accepted parameter
  change, so that a recording carries it and ``analyze`` reruns the bag with exactly it.

Resonances are weighed by the cam's acceleration spectrum: when ``valvetrain/derived`` names the
sim's config file, overrides and valve, the node loads that cam event and computes its order
amplitudes (:mod:`valvetrain_twin.monitor.harmonics`); orders below ``harmonic_min_pct`` of the
strongest are not flagged.

Camshaft mode (``camshaft_mode:=true``, sim_node's ``camshaft_config``): one subscription of
``camshaft/samples`` (every lobe in one message, dim[0] = the lobes), one :class:`StreamMonitor` per
lobe fed from its slice, each with the derived quantities of its own valvetrain (the ``lobes`` list of
``valvetrain/derived``); every event carries ``lobe``, ``cylinder`` and ``valvetrain`` and its summary
starts with the lobe name; the diagnostics hold one status per lobe, ``<node>: <lobe>`` (e.g.
``monitor_node: c3_exhaust``), and ``<node>: camshaft`` with the worst level and the lobes not OK.

Parameters: the keys of :data:`valvetrain_twin.monitor.PARAMS` (edge units: ``_deg``, ``_mm``,
``_pct``, ``_n``, ``_s``; see ``config/monitor_node.yaml``), with descriptors and ranges; a change
(``ros2 param set`` / SetParameters) is validated as a whole by ``MonitorConfig.from_params`` and
rejected with the reason, else applied from the next block (open events are kept).

    monitor_node --ros-args --params-file config/monitor_node.yaml
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ThreadPoolExecutor

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from ..config import config_roots
from ..crank_input import InputLag
from ..contract import CAMSHAFT_SAMPLES, CHANNELS, CRANK_JOINT, DIAGNOSTICS_TOPIC, MAX_BLOCK_SAMPLES, block_from_cdr, \
    crank_batch_from_cdr, joint_state_from_cdr, parse_crank_batch, string_from_cdr, unpack_camshaft_block
from ..errors import ConfigError, TwinError
from ..monitor import PARAMS, MonitorConfig, StreamMonitor, channel_names
from ..units import rad_s_to_rpm
from .common import clock_now_s, declare, diag_array, diag_status, json_msg, parse_json_msg, qos_profile, run_node
from .ticks import create_tick

#: node parameters that are not MonitorConfig fields
NODE_PARAMS = {
    "diagnostics_period_s": (1.0, 0.1, 10.0, "period of the diagnostics status [s] (also sent at once on a level change)"),
    "hardware_id": ("valvetrain_twin", None, None, "hardware_id of the diagnostics status"),
    "max_event_logs_per_s": (20, 0, 100000, "events logged one by one per second at most (0: all); the rest "
                             "are counted in one line per second (every event is still published)"),
}
TICK_S = 0.05   # level check period [s]: STALE is reported within stale_timeout + TICK_S
def _num(x) -> float:
    """A JSON number as a float (0.0 when it is none)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return 0.0
    return v if math.isfinite(v) else 0.0


#: severity order of the levels (the camshaft status takes the worst of its lobes)
_SEVERITY = {"OK": 0, "WARN": 1, "STALE": 2, "ERROR": 3}


class MonitorNode(Node):
    """``samples_in_process``: do not subscribe ``valvetrain/samples``; the blocks come by
    :meth:`feed_block` from sim_node in the same process (``twin_node``)."""

    def __init__(self, samples_in_process: bool = False, **kwargs):
        super().__init__("monitor_node", **kwargs)
        defaults = MonitorConfig().to_params()
        values = {}
        for key, spec in PARAMS.items():
            d = defaults[key]
            if spec.kind == "choice":
                values[key] = declare(self, key, d, spec.description, constraints="one of: " + ", ".join(spec.choices))
            elif spec.kind == "int":
                values[key] = declare(self, key, int(d), spec.description, lo=spec.lo, hi=spec.hi)
            else:
                values[key] = declare(self, key, float(d), spec.description, lo=spec.lo, hi=spec.hi)
        self.period = float(declare(self, "diagnostics_period_s", *_np("diagnostics_period_s"), read_only=True))
        #: how late the blocks reach the monitor (now − the last sample's stamp): its alarms are that late
        self.lag = InputLag()
        self.hardware_id = str(declare(self, "hardware_id", NODE_PARAMS["hardware_id"][0],
                                       NODE_PARAMS["hardware_id"][3], read_only=True))
        self.max_logs = int(declare(self, "max_event_logs_per_s", *_np("max_event_logs_per_s"), read_only=True))
        self.crank_status = bool(declare(self, "crank_status", False, "also subscribe crank_angle / crank_readings to show the crank "
                                         "speed and input age in the status (costs a callback per crank message; "
                                         "the engine speed is shown from the samples either way)", read_only=True))
        extra = declare(self, "allowed_config_roots", [], "folders the config_file named by valvetrain/derived may be "
                        "in (read for the cam spectrum), besides the shipped config folder and the working directory",
                        array_type="string", read_only=True)
        self.config_roots = config_roots(extra)
        self.camshaft = bool(declare(self, "camshaft_mode", False, "monitor every lobe of camshaft/samples (sim_node "
                                     "camshaft_config): one monitor and one diagnostics status per lobe",
                                     read_only=True))
        self.bench = self._bench_mode()
        if self.camshaft and self.bench is not None:
            raise ConfigError("monitor_node: bench mode (bench_config_file) and camshaft_mode cannot be combined")
        cfg = MonitorConfig.from_params(values, path="monitor_node")   # ConfigError -> exit 2, one line
        # events are published and logged, the node keeps none (kept, they grew ~20 MB per engine hour at
        # float speeds: issue 6 soak)
        self.mon = StreamMonitor(cfg, clock=time.monotonic, keep_events=False)
        self.status_name = f"{self.get_name()}: valvetrain monitor"
        #: camshaft mode: lobe name -> its StreamMonitor, and its identity from valvetrain/derived
        self.lobe_mons: dict[str, StreamMonitor] = {}
        self.lobe_info: dict[str, dict] = {}

        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos_profile("diagnostics"))
        self.pub_events = self.create_publisher(String, "valvetrain/events", qos_profile("events"))
        self.pub_params = self.create_publisher(String, "valvetrain/monitor_params", qos_profile("latched"))
        # raw=True: every input as its CDR bytes, whose sizes are checked before anything proportional to
        # them is built (contract.block_from_cdr, ...: a block of more than max_block_samples is refused
        # from its header; issue 11 §6)
        self.max_block_samples = int(declare(self, "max_block_samples", MAX_BLOCK_SAMPLES, "largest sample block "
                                             "taken [samples]; larger ones are refused and counted",
                                             lo=1, hi=MAX_BLOCK_SAMPLES, read_only=True))
        if self.camshaft:   # (the camshaft stream is taken as a message: not bounded by max_block_samples)
            if not samples_in_process:    # twin_node: the blocks by feed_camshaft_block
                self.create_subscription(Float64MultiArray, CAMSHAFT_SAMPLES, self._on_camshaft_samples,
                                         qos_profile("samples"))
        elif not samples_in_process:
            self.create_subscription(Float64MultiArray, "valvetrain/samples", self._on_samples, qos_profile("samples"),
                                     raw=True)
        if self.crank_status:
            self.create_subscription(JointState, "crank_angle", self._on_crank, qos_profile("sensor"), raw=True)
            self.create_subscription(Float64MultiArray, "crank_readings", self._on_crank_batch, qos_profile("sensor"),
                                     raw=True)
        self._derived_gen = 0
        self._cam_result = None
        self._cam_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="monitor-cam-orders")
        self.create_subscription(String, "valvetrain/derived", self._on_derived, qos_profile("latched"), raw=True)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)

        self._last_level: str | None = None
        self._last_pub = -math.inf
        self._crank_speed = math.nan
        self._crank_wall: float | None = None
        self.bad_blocks = 0
        self._warned: set[str] = set()
        self.events_published = 0
        self._log_window = time.monotonic()
        self._logged_in_window = 0
        self._unlogged = 0
        create_tick(self, TICK_S, self._tick)
        self.get_logger().info(
            f"monitoring {CAMSHAFT_SAMPLES + ' (every lobe)' if self.camshaft else 'valvetrain/samples'}: float <= {cfg.float_force_threshold:g} N over >= "
            f"{math.degrees(cfg.float_min_span):g} cam deg ({cfg.float_source}), resonance band "
            f"+-{cfg.resonance_band * 100:g} % up to order {cfg.harmonic_max}, STALE after {cfg.stale_timeout:g} s")
        self._publish_params()
        self._publish_status(force=True)

    def _bench_mode(self):
        """Bench mode (docs/bench_data.md): with ``bench_config_file`` set, the model of that config runs
        beside the measured blocks (:class:`valvetrain_twin.bench.live.LiveBenchCompare`) and a second
        diagnostics status reports the lift deviation per cycle."""
        path = str(declare(self, "bench_config_file", "", "bench mode: twin config whose model runs beside the "
                           "measured sample blocks ('' = off)", read_only=True))
        over = list(declare(self, "bench_overrides", [], "bench mode: key=value overrides of bench_config_file",
                            array_type="string", read_only=True))
        valve = str(declare(self, "bench_valve", "", "bench mode: valvetrain of the config ('' = its only one, "
                            "else exhaust)", read_only=True))
        model = str(declare(self, "bench_model", "1dof", "bench mode: dynamics model", read_only=True,
                            constraints="one of: 1dof, 2dof, ohc"))
        self.bench_warn = float(declare(self, "bench_lift_warn_mm", 0.1, "bench mode: WARN when a cycle's largest "
                                        "|model - measured| lift exceeds this [mm]", lo=0.0, hi=100.0, read_only=True))
        if not path:
            return None
        from ..bench.live import LiveBenchCompare
        from ..config import check_config_path, load_config
        from ..dynamics import load_valvetrain
        from ..dynamics.models import model_names

        if model not in model_names():
            raise ConfigError(f"monitor_node: bench_model = {model!r}: expected one of {', '.join(model_names())}")

        real = check_config_path(path, self.config_roots, "bench_config_file")
        cfg, _ = load_config(real, over)
        vts = cfg.get("valvetrains") if isinstance(cfg.get("valvetrains"), dict) else {}
        valve = valve or (next(iter(vts)) if len(vts) == 1 else "exhaust")
        vt = load_valvetrain(cfg, valve)
        self.bench_name = f"{self.get_name()}: bench vs model"
        self.bench_desc = f"{model} model of the {valve} valve ({path})"
        self.get_logger().info(f"bench mode: the {self.bench_desc} runs beside the measured blocks; "
                               f"WARN above {self.bench_warn:g} mm lift deviation in a cycle")
        return LiveBenchCompare(vt, model=model)

    def _bench_status(self):
        sm = self.bench.summary()
        last = sm["last"]
        if last is None:
            level, msg = "OK", "no cycle compared yet"
        else:
            level = "WARN" if last["lift_max_mm"] > self.bench_warn else "OK"
            msg = (f"last cycle {last['cycle']} at {last['speed_rpm']:.0f} rpm: lift rms {last['lift_rms_mm']:.4f} mm, "
                   f"max {last['lift_max_mm']:.4f} mm" + (f" > {self.bench_warn:g} mm" if level == "WARN" else ""))
        values = {"model": self.bench_desc, "cycles compared": str(sm["cycles"]), "model restarts": str(sm["restarts"])}
        if last is not None:
            values.update({"last cycle lift rms [mm]": f"{last['lift_rms_mm']:.5f}",
                           "last cycle lift max [mm]": f"{last['lift_max_mm']:.5f}",
                           "worst cycle": str(sm["worst"]["cycle"]),
                           "worst cycle lift max [mm]": f"{sm['worst']['lift_max_mm']:.5f}"})
        return level, diag_status(self.bench_name, level, msg, values, hardware_id=self.hardware_id)

    def _publish_params(self) -> None:
        d = self.mon.effective()
        d["node"] = self.get_fully_qualified_name()
        self.pub_params.publish(json_msg(d))

    # ------------------------------------------------------------------ inputs
    def _on_samples(self, msg) -> None:
        """A sample block: its CDR bytes (or a Float64MultiArray)."""
        from .common import unpack_block

        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                block, channels = block_from_cdr(msg, self.max_block_samples)
            else:
                block, channels = unpack_block(msg)
        except TwinError as exc:
            self.bad_blocks += 1
            self._warn_once(f"block:{type(exc).__name__}", f"sample block rejected: {exc} (further ones counted)")
            return
        self.feed_block(block, channels)

    def feed_block(self, block, channels=CHANNELS) -> None:
        """One sample block (n × C, columns ``channels``): events published and logged, status updated."""
        try:
            events = self.mon.feed(block, channels)
        except TwinError as exc:
            self.bad_blocks += 1
            self._warn_once(f"block:{type(exc).__name__}", f"sample block rejected: {exc} (further ones counted)")
            return
        self.lag.update(self.mon.last_time, clock_now_s(self))
        if self.bench is not None:
            try:
                if self.bench.feed(block, channels):
                    lv, _st = self._bench_status()
                    if lv != getattr(self, "_bench_level", None):
                        self._bench_level = lv
                        self._publish_status(force=True)
            except TwinError as exc:
                self._warn_once("bench", f"bench comparison: {exc}")
        for ev in events:
            d = ev.to_dict()
            self.pub_events.publish(json_msg(d))
            self.events_published += 1
            self._log_event(ev)
        if self.mon.level() != self._last_level:
            self._publish_status(force=True)

    # ------------------------------------------------------------------ camshaft mode
    def _lobe_monitor(self, name: str) -> StreamMonitor:
        mon = self.lobe_mons.get(name)
        if mon is None:
            mon = StreamMonitor(self.mon.config, clock=time.monotonic)
            info = self.lobe_info.get(name)
            if info is not None:
                self._lobe_derived(mon, info)
            self.lobe_mons[name] = mon
        return mon

    def _lobe_derived(self, mon: StreamMonitor, info: dict) -> None:
        from ..monitor import cam_orders_from_derived

        mon.set_derived(info)
        # the cam spectrum per distinct (config, valvetrain): 12 lobes share 2 (each load ~0.1-0.5 s; 12 of them
        # at start stalled the node for seconds, and its reliable reader held sim_node back by as long)
        key = (str(info.get("config_file")), str(info.get("valve")), str(info.get("overrides")))
        cache = self.__dict__.setdefault("_orders_cache", {})
        if key not in cache:
            cache[key] = cam_orders_from_derived(info, roots=self.config_roots)
        amps, source = cache[key]
        mon.set_cam_orders(amps, source)

    def _stagger_estimates(self) -> None:
        """The lobes' Ω-estimator windows (a spectrum, ~1 ms, every ``estimate_window_cycles`` revolutions
        of a lobe) staggered: lobe k in the order of their phase on the shaft ends its window k mod window
        revolutions later. The two lobes of a cylinder (and the next cylinder's, 60 cam deg on) end their
        revolutions in the same 10-reading block; with the windows in step their 2–4 spectra came in one
        block (3.7–7 ms of monitor_node's CPU at once). Each estimate is still that of its own window's
        revolutions; only the windows' phase differs."""
        w = int(self.mon.config.estimate_window_cycles)
        order = sorted(self.lobe_mons, key=lambda n: (_num(self.lobe_info.get(n, {}).get("offset_cam_deg")), n))
        for k, name in enumerate(order):
            self.lobe_mons[name].cycles.set_estimate_phase(k % w)

    def _on_camshaft_samples(self, msg: Float64MultiArray) -> None:
        """One camshaft block (L x N x C): each lobe's N x C slice to its own monitor; events tagged."""
        try:
            block, lobes, channels = unpack_camshaft_block(msg)
        except TwinError as exc:
            self.bad_blocks += 1
            self._warn_once(f"block:{type(exc).__name__}", f"camshaft block rejected: {exc} (further ones counted)")
            return
        self.feed_camshaft_block(block, lobes, channels)

    def feed_camshaft_block(self, block, lobes, channels) -> None:
        """One camshaft block (L × N × C, lobe names ``lobes``, columns ``channels``): each lobe's slice to its
        own monitor, its events tagged and published, the status updated (twin_node calls it directly).
        The channel names are parsed once for the block (not once per lobe), and the lobes' level is asked
        once after it (it was asked twice: 36 → 24 ``StreamMonitor.level`` calls a block of 12 lobes)."""
        before = self._level()
        names = channel_names(channels)
        for j, name in enumerate(lobes):
            mon = self._lobe_monitor(name)
            try:
                events = mon.feed(block[j], names)
            except TwinError as exc:
                self.bad_blocks += 1
                self._warn_once(f"block:{type(exc).__name__}", f"camshaft block rejected ({name}): {exc}")
                continue
            info = self.lobe_info.get(name, {})
            for ev in events:
                d = ev.to_dict()
                d.update(lobe=name, cylinder=info.get("cylinder"), valvetrain=info.get("valvetrain"))
                d["summary"] = f"{name}: {d['summary']}"
                self.pub_events.publish(json_msg(d))
                self.events_published += 1
                self._log_event(ev, prefix=f"{name}: ")
            mon.events.clear()
        after = self._level()
        if after != before or after != self._last_level:
            self._publish_status(force=True)

    def _level(self) -> str:
        if not self.camshaft:
            return self.mon.level()
        if not self.lobe_mons:
            return "STALE"
        return max((m.level() for m in self.lobe_mons.values()), key=lambda lv: _SEVERITY.get(lv, 3))

    def _camshaft_statuses(self, now: float) -> tuple[str, list]:
        out, worst, bad = [], "OK", []
        for name, mon in self.lobe_mons.items():
            st = mon.status(now)
            info = self.lobe_info.get(name, {})
            values = {"lobe": name, "cylinder": str(info.get("cylinder", "?")),
                      "valvetrain": str(info.get("valvetrain", "?")), **st.values}
            out.append(diag_status(f"{self.get_name()}: {name}", st.level, f"{name}: {st.message}", values,
                                   hardware_id=self.hardware_id))
            if _SEVERITY.get(st.level, 3) > _SEVERITY.get(worst, 3):
                worst = st.level
            if st.level != "OK":
                bad.append((st.level, name))
        # the worst first (a long list is cut in a one-line summary: the ERROR lobes must not be what is cut)
        bad = [f"{name} {lv}" for lv, name in sorted(bad, key=lambda b: -_SEVERITY.get(b[0], 3))]
        if not self.lobe_mons:
            worst = "STALE"
        msg = (f"{len(self.lobe_mons)} lobes, " + (", ".join(bad) if bad else "all OK")) if self.lobe_mons \
            else f"no {CAMSHAFT_SAMPLES} block yet"
        values = {"lobes": ", ".join(self.lobe_mons), "lobes not OK": ", ".join(bad) or "none",
                  "events published": str(self.events_published)}
        if self.bad_blocks:
            values["rejected blocks"] = str(self.bad_blocks)
        head = diag_status(f"{self.get_name()}: camshaft", worst, msg, values, hardware_id=self.hardware_id)
        return worst, [head] + out

    def _on_crank(self, msg) -> None:
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                _, names, _, vel = joint_state_from_cdr(msg)
            else:
                names, vel = list(msg.name), msg.velocity
            i = names.index(CRANK_JOINT) if names else 0
            w = float(vel[i])
        except (ValueError, IndexError, TwinError):
            self._warn_once("crank", f"crank_angle without joint {CRANK_JOINT!r} velocity: ignored")
            return
        self._crank_speed = w
        self._crank_wall = time.monotonic()

    def _on_crank_batch(self, msg) -> None:
        try:
            a = crank_batch_from_cdr(msg) if isinstance(msg, (bytes, bytearray, memoryview)) else parse_crank_batch(msg)
        except ValueError as exc:
            self._warn_once("crank", f"crank_readings message ignored: {exc}")
            return
        if len(a):
            self._crank_speed = float(a[-1, 2])
            self._crank_wall = time.monotonic()

    def _on_derived(self, msg) -> None:
        """valvetrain/derived: its CDR bytes (at most contract.MAX_JSON_BYTES), or a String."""
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                msg = String(data=string_from_cdr(msg))
            d = parse_json_msg(msg)
            if not isinstance(d, dict):
                raise ValueError("not a JSON object")
        except (TwinError, ValueError) as exc:
            self._warn_once("derived", f"valvetrain/derived ignored: {exc}")
            return
        if self.camshaft:
            lobes = d.get("lobes") if isinstance(d.get("lobes"), list) else []
            for info in lobes:
                if isinstance(info, dict) and isinstance(info.get("lobe"), str):
                    self.lobe_info[info["lobe"]] = info
                    self._lobe_derived(self._lobe_monitor(info["lobe"]), info)
            self._stagger_estimates()
            if not lobes:
                self._warn_once("derived", "camshaft_mode: valvetrain/derived has no lobes (sim_node not in camshaft "
                                "mode?)")
            self.get_logger().info(f"derived quantities of {len(lobes)} lobes received")
            return
        self.mon.set_derived(d)
        Om, src = self.mon.omega_source()
        self.get_logger().info(f"derived quantities received: Omega = {Om:.1f} rad/s ({src}), surge = "
                               f"{self.mon.surge_hz:.1f} Hz; loading the cam spectrum")
        self._publish_params()
        # the cam spectrum loads the config the message names (up to 1 MiB of YAML: seconds): in a worker
        # thread, so that the blocks keep being monitored; the newest message's result is taken in _tick
        self._derived_gen += 1
        self._cam_pool.submit(self._load_cam_orders, d, self._derived_gen)

    def _load_cam_orders(self, d: dict, gen: int) -> None:
        """Worker thread: the cam-order amplitudes of a derived message (changes nothing but a slot)."""
        from ..monitor import cam_orders_from_derived

        if gen != self._derived_gen:
            return          # a newer message came meanwhile
        self._cam_result = (gen, *cam_orders_from_derived(d, roots=self.config_roots))

    def _take_cam_orders(self) -> None:
        """On the executor: swap in the cam orders the worker loaded, when they belong to the newest message."""
        res, self._cam_result = self._cam_result, None
        if res is None or res[0] != self._derived_gen:
            return
        _, amps, source = res
        self.mon.set_cam_orders(amps, source)
        if amps is None:
            self._warn_once("cam_orders", f"resonance orders not weighed by the cam spectrum: {source}")
        self.get_logger().info(f"cam orders: {source}")
        self._publish_params()

    def _log_event(self, ev, prefix: str = "") -> None:
        """Log each event once, at most ``max_event_logs_per_s`` per second (the rest counted)."""
        now = time.monotonic()
        if now - self._log_window >= 1.0:
            self._flush_unlogged()
            self._log_window, self._logged_in_window = now, 0
        if self.max_logs and self._logged_in_window >= self.max_logs:
            self._unlogged += 1
            return
        self._logged_in_window += 1
        self.get_logger().warning(prefix + ev.describe())

    def _flush_unlogged(self) -> None:
        if self._unlogged:
            self.get_logger().warning(f"{self._unlogged} further events in the last second not logged one by one "
                                      f"(max_event_logs_per_s = {self.max_logs}; all are on valvetrain/events)")
            self._unlogged = 0

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ parameters
    def _candidate(self, params) -> MonitorConfig:
        values = {k: self.get_parameter(k).value for k in PARAMS}
        for p in params:
            if p.name in PARAMS:
                values[p.name] = p.value
        return MonitorConfig.from_params(values, path="monitor_node")

    def _validate(self, params) -> SetParametersResult:
        if not any(p.name in PARAMS for p in params):
            return SetParametersResult(successful=True)
        try:
            self._candidate(params)
        except ConfigError as exc:
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        if not any(p.name in PARAMS for p in params):
            return
        cfg = self._candidate([])
        self.mon.reconfigure(cfg)
        for mon in self.lobe_mons.values():
            mon.reconfigure(cfg)
        self._publish_params()
        self.get_logger().info("parameters applied from the next block: " +
                               ", ".join(f"{p.name}={p.value}" for p in params))

    def on_shutdown(self) -> None:
        self._cam_pool.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ diagnostics
    def _tick(self) -> None:
        if self._cam_result is not None:
            self._take_cam_orders()
        if self._unlogged and time.monotonic() - self._log_window >= 1.0:
            self._flush_unlogged()
            self._log_window, self._logged_in_window = time.monotonic(), 0
        self._publish_status()

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.camshaft:
            level = self._level()
            if not force and level == self._last_level and now - self._last_pub < self.period:
                return
            level, statuses = self._camshaft_statuses(now)
            self.pub_diag.publish(diag_array(statuses, stamp=self.get_clock().now().to_msg()))
            if level != self._last_level:
                if self._last_level is not None:
                    self.get_logger().info(f"camshaft status {self._last_level} -> {level}: {statuses[0].message}")
                self._last_level = level
            self._last_pub = now
            return
        if not force and self.mon.level(now) == self._last_level and now - self._last_pub < self.period:
            return          # (the level alone: status() builds its key-values, ~50 µs, 20 times a second)
        st = self.mon.status(now)
        values = dict(st.values)
        if self.crank_status:
            values["crank speed [rpm]"] = (f"{rad_s_to_rpm(self._crank_speed):.1f}" if math.isfinite(self._crank_speed)
                                           else "n/a")
            values["crank input age [s]"] = f"{now - self._crank_wall:.2f}" if self._crank_wall is not None else "never"
        values["events published"] = str(self.events_published)
        lag = self.lag.take_max()
        values["samples lag [ms]"] = (f"{1e3 * lag:.1f} (now - the newest sample's stamp; "
                                      f"worst {1e3 * self.lag.worst_s:.0f})" if math.isfinite(lag) else "n/a")
        if self.bad_blocks:
            values["rejected blocks"] = str(self.bad_blocks)
        status = diag_status(self.status_name, st.level, st.message, values, hardware_id=self.hardware_id)
        statuses = [status] + ([self._bench_status()[1]] if self.bench is not None else [])
        self.pub_diag.publish(diag_array(statuses, stamp=self.get_clock().now().to_msg()))
        if st.level != self._last_level:
            if self._last_level is not None:
                self.get_logger().info(f"status {self._last_level} -> {st.level}: {st.message}")
            self._last_level = st.level
        self._last_pub = now


def _np(key: str):
    default, lo, hi, desc = NODE_PARAMS[key]
    return default, desc, lo, hi


def main(args: list[str] | None = None) -> int:
    return run_node(MonitorNode, args=args, name="monitor_node")


if __name__ == "__main__":
    sys.exit(main())
