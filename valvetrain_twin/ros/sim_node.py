"""``sim_node`` — crank angle in, valvetrain samples out.

Subscribes ``crank_angle`` (``sensor_msgs/JointState``, joint ``crankshaft``, one reading a message)
and ``crank_readings`` (``std_msgs/Float64MultiArray``, several readings a message: the encoder
publishes on one of the two; the samples of a batch are sent when it has been run), checks every reading
with :class:`valvetrain_twin.crank_input.CrankInputGuard`, advances the dynamics
(:class:`valvetrain_twin.dynamics.Stepper`) to cam angle θ = crank angle / 2 and publishes:

* ``valvetrain/samples`` (``std_msgs/Float64MultiArray``) — blocks of samples at uniform cam-angle
  spacing ``spacing_deg``, channels and layout of :mod:`valvetrain_twin.contract`. A block is sent
  once it holds ``block_min_samples`` samples or its first sample waited ``block_max_delay_s``
  (wall), never more than ``block_max_samples`` rows; a block never spans a model change or a
  resynchronisation (the dynamics restarted at a new angle). A crank batch's samples go out at the
  end of its message, or of every ``publish_every_messages``-th message (twin_node: 2, the in-process
  monitor still gets each message's samples at once; ``block_min_samples`` then does not cut a block
  before that message, ``block_max_samples`` and ``max(0.05 s, block_max_delay_s)`` do).
* ``valvetrain/joint_states`` (``sensor_msgs/JointState``) — the last sample of the newest block, at
  most ``joint_states_rate_hz`` (50 Hz):
  ``camshaft`` (θ [rad], ω [rad/s], drive torque [N·m]), ``valve`` (lift [m], velocity [m/s],
  contact force [N]).
* ``valvetrain/derived`` (``std_msgs/String``, JSON, transient local = latched) — Ω, f, surge
  frequency, quasi-static separation speed, model, valve, spacing, channel list with units;
  re-sent after every accepted parameter change.
* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) — ``sim_node: crank input`` (input health:
  OK / WARN with counts of faults / STALE when silent) and ``sim_node: dynamics`` (model, spacing,
  samples published), at ``diagnostics_rate_hz`` and at once when the input level changes.

Bad crank input (NaN/inf, duplicate, out of order, jump back, skip, stall, long gap) is logged once
per kind, counted in diagnostics, and the dynamics resynchronise; the node never crashes on input
and never publishes a non-finite value.

Parameters (declared with descriptors and ranges; ``config/sim_node.yaml``):
``config_file`` (YAML of the dynamics, '' = shipped ``config/dmu_engine.yaml``), ``valve``,
``model`` (1dof | 2dof | ohc), ``spacing_deg`` [cam deg], ``set`` (string array of
``yaml.path=value`` overrides of that YAML, exactly like the CLI's ``--set``, e.g.
``valvetrains.exhaust.springs.0.preload_n=600.0``), block and guard settings. ``valve``,
``model``, ``spacing_deg``, ``config_file`` and ``set`` may change at runtime (``ros2 param set``
or a SetParameters call): the change is validated first (the valvetrain is loaded), refused with
the loader's reason when invalid, and applied from the next block. A SetParameters call over DDS is
checked in a worker thread (:mod:`.param_service`; at most ``validation_timeout_s``), so that the
crank input keeps being processed meanwhile; its reply comes once the change is checked and applied
or refused.

Typed valvetrain parameters (:mod:`valvetrain_twin.ros.vt_params`): one DOUBLE (INTEGER for
``spring_elements``) per numeric leaf of ``valvetrains.<valve>`` plus ``events.<valve>.rocker_ratio``
and ``lash_mm``, named by the YAML path (``valvetrains.exhaust.springs.0.preload_n``), in the YAML's
units, the descriptor naming unit and the loader's range (recorded from the loader itself). A change
of one or several is checked by re-loading the valvetrain with them (the CLI's checker), refused with
its one-line reason (old value kept) or applied from the next block (``valvetrain/derived``
re-latched, with ``typed_overrides``). Precedence: YAML < ``set`` < typed values set explicitly
(params file / ``-p`` at start, or a runtime change); a ``set`` item added or changed later wins over
a typed value at or below its path (the later write), and the typed parameters then show the new
value. A change of ``valve`` or ``config_file`` re-reads the section: the typed parameters are
undeclared / declared anew from the YAML (+ ``set``) and earlier explicit typed values are dropped;
such a change cannot carry typed values in the same atomic call.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from diagnostic_msgs.msg import DiagnosticArray

from ..config import MAX_ENGINE_RPM, config_roots
from ..contract import CAMSHAFT_CHANNELS, CAMSHAFT_SAMPLES, CHANNEL_INDEX, CHANNELS, CRANK_JOINT, DIAGNOSTICS_TOPIC, \
    MAX_BLOCK_SAMPLES, channel_label, crank_batch_from_cdr, joint_state_from_cdr, multiarray_to_cdr, parse_crank_batch
from ..crank_input import CrankInputGuard, InputLag
from ..dynamics import Stepper
from ..dynamics.models import model_names
from ..dynamics.stepper import SPACING_RANGE_DEG
from ..errors import ConfigError, InputError, TwinError
from ..live_camshaft import CamshaftConfig, CamshaftStepper, lobe_major
from ..live_sim import TRACK_TAU_S, LiveSim
from ..sim_config import RECONF, BlockBatcher, SimConfig
from ..units import DEG, RPM
from .. import vt_params
from .common import clock_now_s, declare, diag_array, diag_status, json_msg, qos_profile, \
    run_node, sec_to_stamp, stamp_to_sec
from .param_service import OffExecutorParameterService
from .ticks import create_tick

SPACING_DEG = SPACING_RANGE_DEG   # the Stepper's output spacing range [cam deg]
_I = CHANNEL_INDEX


def _param_value(leaf, value):
    """Value of a typed leaf as its ROS type (INTEGER / DOUBLE)."""
    return int(value) if leaf.integer else float(value)


class SimNode(Node):
    """The simulation node (see module docstring): ROS parameters, topics and diagnostics around the
    ROS-free parts: :class:`~valvetrain_twin.sim_config.SimConfig` (the configuration and its precedence
    rules), :class:`~valvetrain_twin.live_sim.LiveSim` (guard + dynamics) and
    :class:`~valvetrain_twin.sim_config.BlockBatcher` (rows into blocks)."""

    # the configuration in force (SimConfig's)
    cfg = property(lambda self: self.conf.cfg)
    config_path = property(lambda self: self.conf.path)
    _vt = property(lambda self: self.conf.valvetrain)
    _vt_over = property(lambda self: self.conf.typed)

    def __init__(self, publish_every_default: int = 1, **kwargs):
        # the parameter services are OffExecutorParameterService's (below): the set ones on a thread of their own
        off_executor = kwargs.get("start_parameter_services", True)
        kwargs["start_parameter_services"] = False
        super().__init__("sim_node", **kwargs)
        #: incremented whenever a change of the configuration is applied (the off-executor check's guard)
        self.param_generation = 0
        self._prepared: tuple | None = None     # (params list, Proposal or None) checked off the executor
        cfg = {
            "config_file": declare(self, "config_file", "", "dynamics YAML ('' = shipped config/dmu_engine.yaml)"),
            "valve": declare(self, "valve", "exhaust", "valve (valvetrains.<valve> in the YAML)"),
            "model": declare(self, "model", "1dof", "dynamics model: 1dof | 2dof | ohc",
                             constraints="one of " + ", ".join(model_names())),
            "spacing_deg": declare(self, "spacing_deg", 0.5, "sample spacing [cam deg]", lo=SPACING_DEG[0],
                                   hi=SPACING_DEG[1]),
            "set": declare(self, "set", [], "overrides yaml.path=value of the dynamics YAML", array_type="string"),
        }
        self.camshaft_file = str(declare(
            self, "camshaft_config", "", "camshaft mode: a camshaft layout file (config/camshaft/*.yaml): the whole "
            "camshaft runs from the crank, published on camshaft/samples ('' = the single valve of config_file; "
            "set applies to the camshaft document)", read_only=True))
        coupling = declare(self, "coupling_samples", 0, "camshaft mode: output samples per coupling interval of the "
                           "lobes and the shaft torsion (0 = auto: an interval of at most 1 cam deg)", lo=0, hi=64,
                           read_only=True)
        extra = declare(self, "allowed_config_roots", [], "folders a runtime config_file may be in, besides the "
                        "shipped config folder, the working directory and the start config_file's folder",
                        array_type="string", read_only=True)
        start = [os.path.dirname(os.path.realpath(cfg["config_file"]))] if cfg["config_file"] else []
        self.config_roots = config_roots([*extra, *start])
        self.block_min = declare(self, "block_min_samples", 1024, "send a block once it holds this many samples "
                                 "(or at block_max_delay_s; with publish_every_messages > 1 at the N-th message)",
                                 lo=1, hi=MAX_BLOCK_SAMPLES, read_only=True)
        self.block_max = declare(self, "block_max_samples", 16384, "largest block [samples] (16384 x 14 "
                                 "doubles = 1.8 MB; readers take at most contract.MAX_BLOCK_SAMPLES)", lo=1,
                                 hi=MAX_BLOCK_SAMPLES, read_only=True)
        self.block_delay = declare(self, "block_max_delay_s", 0.005, "send a block once its first sample "
                                   "waited this long [s wall]", lo=0.0, hi=10.0, read_only=True)
        self.publish_every = declare(self, "publish_every_messages", int(publish_every_default),
                                     "send the blocks of every N-th crank message; the in-process consumers "
                                     "(twin_node's monitor) get each message's samples at once, so alarms are "
                                     "not delayed (default 1 standalone, 2 in twin_node)", lo=1, hi=100,
                                     read_only=True)
        self.guard = CrankInputGuard(
            jump_tol_rad=declare(self, "jump_tol_deg", 10.0, "crank-angle step tolerance before skip / jump back "
                                 "[deg crank]", lo=0.01, hi=360.0, read_only=True) * DEG,
            stall_s=declare(self, "stall_s", 0.05, "angle frozen this long = stall [s]", lo=0.001, hi=60.0,
                            read_only=True),
            gap_s=declare(self, "gap_s", 2.0, "silence that restarts the dynamics (an engine stop) [s]", lo=0.001, hi=60.0,
                          read_only=True),
            stale_s=declare(self, "stale_s", 1.0, "silence that makes the input STALE [s wall]", lo=0.01, hi=600.0,
                            read_only=True),
            warn_hold_s=declare(self, "warn_hold_s", 10.0, "the input's WARN lasts this long after its last fault "
                                "[s wall], then OK with the counts", lo=0.0, hi=1e6, read_only=True),
        )
        self.lag = InputLag(warn_s=declare(self, "lag_warn_s", 0.5, "sim_node running more than this behind its "
                                           "input (now - the newest reading's stamp) is a WARN on its dynamics "
                                           "status: its samples and alarms are that late [s]", lo=0.001, hi=600.0,
                                           read_only=True))
        self._last_stamp = math.nan
        self.publish_js = declare(self, "publish_joint_states", True, "publish valvetrain/joint_states",
                                  read_only=True)
        js_rate = declare(self, "joint_states_rate_hz", 20.0, "largest rate of valvetrain/joint_states [Hz, wall]: "
                          "the last sample of the newest block (a display topic; every sample is in the blocks)",
                          lo=0.1, hi=10000.0, read_only=True)
        self._js_period = 1.0 / js_rate
        self._js_next = 0.0
        diag_rate = declare(self, "diagnostics_rate_hz", 1.0, "diagnostics rate [Hz]", lo=0.1, hi=100.0,
                            read_only=True)
        speed_quantum = declare(self, "speed_quantum", 1e-3, "relative speed resolution of the stepper's "
                                "propagator cache [-] (firing-order ripple makes every reading a new speed)",
                                lo=1e-6, hi=0.05, read_only=True)
        # typed valvetrain parameters: one per numeric leaf of valvetrains.<valve> (+ rocker ratio, lash)
        self._vt_leaves: dict = {}      # name -> vt_params.Leaf: the declared ones (YAML + set values)
        self._internal = False          # True while the node sets / declares its own parameters
        if self.camshaft_file:   # camshaft mode: every lobe on the shaft (ConfigError: a bad start, one line)
            self.conf = CamshaftConfig(self.camshaft_file, cfg["set"], cfg["spacing_deg"], coupling)
            self.stepper = CamshaftStepper(self.conf.camshaft, speed_quantum=speed_quantum)
            engine = self.conf.engine()
        else:
            self.conf = SimConfig(cfg, self.config_roots)       # ConfigError: a bad start, one line
            # typed values from the params file / -p: checked by the loader like any change
            self.conf.start_typed(self._declare_leaves(list(self.conf.leaves.values()), at_start=True))
            vt = self.conf.valvetrain
            self.stepper = Stepper(vt, model=self.cfg["model"], spacing_deg=self.cfg["spacing_deg"],
                                   speed_quantum=speed_quantum)
            engine = vt.engine
        self._pending_vt = None
        #: in-process consumers of every sample (twin_node: the monitor), called as sink(rows) once per
        #: crank message (:meth:`add_block_sink`)
        self.block_sinks: list = []
        max_rpm = declare(self, "max_engine_rpm", 0.0, "crank readings faster than this are dropped as implausible "
                          "[rpm]; 0 = 2 x the engine's overspeed (engine.overspeed_rpm), as the CLI's limit",
                          lo=0.0, hi=MAX_ENGINE_RPM, read_only=True)
        over = float(engine.get("overspeed_rpm", 0.0) or 0.0)
        self.max_engine_rpm = max_rpm or (min(2.0 * over, MAX_ENGINE_RPM) if over > 0 else MAX_ENGINE_RPM)
        self.guard.max_speed_rad_s = self.max_engine_rpm * RPM
        self._derived_cache = None
        self._warm_up()
        self.live = LiveSim(self.stepper, self.guard, settle=True,
                            late_s=declare(self, "late_s", 0.02, "a crank reading later than this is integrated "
                                           "through on a speed ramp and counted as late [s]", lo=0.0, hi=60.0,
                                           read_only=True),
                            track_tau_s=declare(self, "angle_filter_s", TRACK_TAU_S, "time constant of the crank-angle "
                                                "tracking filter: the angle's disagreement with the reported speed "
                                                "is smoothed over it (encoder noise), 0 = angles as read [s]",
                                                lo=0.0, hi=1.0, read_only=True))

        self.pub_samples = self.create_publisher(Float64MultiArray, CAMSHAFT_SAMPLES if self.camshaft_file
                                                 else "valvetrain/samples", qos_profile("samples"))
        self.pub_js = self.create_publisher(JointState, "valvetrain/joint_states", qos_profile("sensor"))
        self.pub_derived = self.create_publisher(String, "valvetrain/derived", qos_profile("latched"))
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos_profile("diagnostics"))
        self.pub_events = self.create_publisher(String, "valvetrain/events", qos_profile("events"))
        # raw=True: the CDR bytes; their sizes are checked before anything proportional to them is built
        # (contract.joint_state_from_cdr / crank_batch_from_cdr; issue 11 §6)
        self.sub = self.create_subscription(JointState, "crank_angle", self._on_crank, qos_profile("sensor"),
                                            raw=True)
        self.sub_batch = self.create_subscription(Float64MultiArray, "crank_readings", self._on_crank_batch,
                                                  qos_profile("sensor"), raw=True)
        #: in-process consumers of the bytes (CDR) of a topic: "valvetrain/samples" as published,
        #: "crank_readings" as taken (twin_node --record: the recorder in the same process)
        self.raw_sinks: dict[str, list] = {"valvetrain/samples": [], "crank_readings": []}
        self._raw_crank: bytes | None = None     # the crank message's bytes, for the raw sinks once its samples are out
        self._restarted = False
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        timeout = declare(self, "validation_timeout_s", 30.0, "a SetParameters call whose check (loading the "
                          "valvetrain) takes longer than this is refused [s wall]; the check runs off the executor",
                          lo=0.1, hi=600.0, read_only=True)
        self._param_service = OffExecutorParameterService(self, self._prepare_change, self._needs_check,
                                                          timeout_s=timeout) if off_executor else None

        # every N-th message: neither the batcher's wall-clock limit nor its minimum may cut a block between
        # them (at 0.1 deg a message of 20 readings holds 1260 samples, over the 1024 of block_min_samples:
        # twin_node sent a block a message, twice the blocks the recorder and every subscriber take)
        # camshaft mode: a row holds every lobe, so the block limits count lobe-samples (rows = limit / lobes)
        per_row = self.stepper.n_lobes if self.camshaft_file else 1
        block_min = self.block_min if self.publish_every == 1 else self.block_max
        self.batch = BlockBatcher(max(1, block_min // per_row), max(1, self.block_max // per_row),
                                  self.block_delay if self.publish_every == 1 else max(0.05, self.block_delay))
        self._msgs_pending = 0
        # the layout labels of the published blocks (contract.py): sample axis, channels (camshaft: lobes first)
        self._block_labels = ("sample", channel_label(CHANNELS))
        self._cam_labels = ((",".join(self.stepper.lobe_names), "sample", channel_label(CAMSHAFT_CHANNELS))
                            if self.camshaft_file else None)
        self.samples_published = 0
        self.blocks_published = 0
        self._logged: set[str] = set()
        self._last_level = ""
        # input stopped: the rest goes out; as an alarm at the pending rows' due time (set after each message)
        self._flush_tick = create_tick(self, max(self.block_delay, 0.02), self._flush_if_old)
        create_tick(self, 1.0 / diag_rate, self._publish_diagnostics)
        self._diag_period = 1.0 / diag_rate
        self._diag_next = 0.0           # when the next diagnostics are due (monotonic) [s]
        self._publish_derived()
        if self.camshaft_file:
            c = self.conf
            eig = ", ".join(f"{f:.0f}" for f in c.derived()["shaft_eigenfrequencies_hz"][:3])
            self.get_logger().info(
                f"camshaft mode: {self.stepper.n_lobes} lobes ({', '.join(self.stepper.lobe_names)}), spacing "
                f"{self.cfg['spacing_deg']:g} cam deg, coupling every {c.coupling_samples} sample(s), shaft modes "
                f"{eig or 'rigid'} Hz (config {self.config_path}); publishing {CAMSHAFT_SAMPLES}")
            return
        d = self._derived()
        self.get_logger().info(
            f"{self.cfg['valve']} valve, model {self.cfg['model']}, spacing {self.cfg['spacing_deg']:g} cam deg "
            f"(config {self.config_path}); f = {float(d.get('f_n_hz', float('nan'))):.1f} Hz")

    def _warm_up(self) -> None:
        """Run the stepper over a few cam degrees once (JIT compilation, tables) so that the first
        real block is not late; the first crank reading resets it anyway."""
        t0 = time.monotonic()
        self.get_logger().info("loading the dynamics kernels (compiled on a first run: 15-45 s) ...")
        try:
            w = 100.0
            if self.camshaft_file:   # the coupled kernel (numba cache) and the lobes' propagators
                self.stepper.warm_up(w)
                self.get_logger().info(f"dynamics kernels ready in {time.monotonic() - t0:.1f} s")
                return
            self.stepper.reset_settled(cam_angle=0.0, cam_speed=w, time=0.0, max_revs=2)
            self.stepper.reset(cam_angle=0.0, cam_speed=w, time=0.0)
            for k in range(1, 4):
                self.stepper.advance(cam_angle=k * 0.02, cam_speed=w, time=k * 0.02 / w)
        except Exception as exc:  # noqa: BLE001 - reported, the node still starts
            self.get_logger().warning(f"stepper warm-up failed: {exc}")
            return
        self.get_logger().info(f"dynamics kernels ready in {time.monotonic() - t0:.1f} s")

    # ------------------------------------------------------------------------------- parameters
    def _declare_leaves(self, leaves, at_start: bool = False) -> dict:
        """Declare the typed valvetrain parameters ``leaves`` (values: YAML + set). At start a params
        file / ``-p`` value is taken (returned as an explicit typed value); at runtime the YAML's."""
        from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

        explicit: dict = {}
        self._internal = True
        try:
            for leaf in leaves:
                try:
                    p = self.declare_parameter(leaf.name, _param_value(leaf, leaf.value),
                                               vt_params.descriptor(leaf), ignore_override=not at_start)
                except InvalidParameterValueException as exc:
                    reason = str(exc).split("Reason: ", 1)[-1]
                    raise ConfigError(f"sim_node parameter {leaf.name}: {reason}",
                                      f"loader: {leaf.rule()}", path=leaf.name) from None
                except InvalidParameterTypeException as exc:
                    raise ConfigError(f"sim_node parameter {leaf.name}: {exc}",
                                      "write doubles as 1.0" if not leaf.integer else "a whole number",
                                      path=leaf.name) from None
                self._vt_leaves[leaf.name] = leaf
                if at_start and p.value != leaf.value:
                    explicit[leaf.name] = p.value
        finally:
            self._internal = False
        return explicit

    def _sync_leaves(self, new_leaves) -> None:
        """Make the declared typed parameters follow a new valvetrain section (valve, config_file or
        set changed): undeclare the leaves that are gone, declare the new ones, and set the value of
        the others to the effective one (YAML + set + explicit typed values)."""
        from rclpy.parameter import Parameter

        new = {leaf.name: leaf for leaf in new_leaves}
        for name in [n for n in self._vt_leaves if n not in new]:
            self.undeclare_parameter(name)
            del self._vt_leaves[name]
            self._vt_over.pop(name, None)
        self._declare_leaves([leaf for n, leaf in new.items() if n not in self._vt_leaves])
        update = []
        for name, leaf in new.items():
            self._vt_leaves[name] = leaf
            want = _param_value(leaf, self._vt_over.get(name, leaf.value))
            if self.get_parameter(name).value != want:
                update.append(Parameter(name, value=want))
        if update:
            self._internal = True
            try:
                for r in self.set_parameters(update):
                    if not r.successful:
                        self.get_logger().warning(f"typed valvetrain parameter not updated: {r.reason}")
            finally:
                self._internal = False

    def _needs_check(self, params) -> bool:
        """A change that loads a valvetrain (checked off the executor by the parameter service)."""
        return any(p.name in RECONF or p.name in self._vt_leaves for p in params)

    def _prepare_change(self, params):
        """The check of a SetParameters call, in the parameter service's worker thread (it changes
        nothing): the Proposal (with its derived quantities) or None; TwinError refuses."""
        changes = {p.name: p.value for p in params if p.name in RECONF}
        typed = {p.name: p.value for p in params if p.name in self._vt_leaves}
        prop = self.conf.propose(changes, typed)
        if prop is not None:
            prop.derived = _derived_of(prop.valvetrain)
        return prop

    def take_prepared(self, params, prop) -> None:
        """The parameter service hands over the result of :meth:`_prepare_change` for ``params``
        (None: clears it) just before it sets them; :meth:`_validate` then only swaps it in."""
        self._prepared = None if prop is None else (params, prop)

    def _validate(self, params) -> SetParametersResult:
        """A parameter change is checked by SimConfig (the valvetrain it gives is loaded); refused with
        the loader's one-line reason, or kept to be applied by :meth:`_apply`. A SetParameters call over
        DDS was checked already in the parameter service's worker (:meth:`_prepare_change`): its
        result is taken as it is, the executor is not held."""
        if self._internal:
            return SetParametersResult(successful=True)
        if self._prepared is not None and self._prepared[0] is params:
            if self._prepared[1] is not None:
                self._pending_vt = self._prepared[1]
            return SetParametersResult(successful=True)
        changes = {p.name: p.value for p in params if p.name in RECONF}
        typed = {p.name: p.value for p in params if p.name in self._vt_leaves}
        try:
            prop = self.conf.propose(changes, typed)
        except TwinError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        except Exception as exc:  # noqa: BLE001 - a refused change must never kill the node
            return SetParametersResult(successful=False, reason=f"{type(exc).__name__}: {exc}")
        if prop is not None:
            self._pending_vt = prop
        return SetParametersResult(successful=True)

    def _apply(self, params) -> None:
        if self._internal or self._pending_vt is None or \
                not any(p.name in RECONF or p.name in self._vt_leaves for p in params):
            return
        t_apply = time.monotonic()
        prop = self._pending_vt
        self._pending_vt = None
        new = prop.cfg
        self._flush()  # a block never mixes two configurations
        try:
            self.live.reconfigure(valvetrain=prop.valvetrain, model=new["model"], spacing_deg=new["spacing_deg"])
        except TwinError as exc:  # validated already; keep running with the old model
            self.get_logger().error(f"parameter change not applied: {exc}")
            return
        self.conf.commit(prop)
        self.param_generation += 1
        self._derived_cache = getattr(prop, "derived", None)
        if prop.leaves is not None:
            self._sync_leaves(prop.leaves)
        typed = ", ".join(f"{p.name.rsplit('.', 1)[-1]} = {p.value:g}" for p in params if p.name in self._vt_leaves)
        self.get_logger().info(f"applied from the next block: valve {new['valve']}, model {new['model']}, "
                               f"spacing {new['spacing_deg']:g} cam deg, {len(new['set'])} override(s)"
                               + (f", {typed}" if typed else "")
                               + f" ({(time.monotonic() - t_apply) * 1e3:.0f} ms on the executor"
                               + (f", checked in {self._param_service.checks[-1][0]:.2f} s off it)"
                                  if self._param_service is not None and self._param_service.checks else ")"))
        self._publish_derived()

    # ------------------------------------------------------------------------------------ input
    def _log_once(self, kind: str, text: str) -> None:
        if kind not in self._logged:
            self._logged.add(kind)
            self.get_logger().warning(f"crank input: {text} (logged once; counted in diagnostics)")

    def _on_crank(self, msg) -> None:
        """One reading (``crank_angle``; ``msg``: the JointState's CDR bytes, or a JointState)."""
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                t, names, pos, vel = joint_state_from_cdr(msg)
            else:
                t, names, pos, vel = stamp_to_sec(msg.header.stamp), list(msg.name), msg.position, msg.velocity
            i = names.index(CRANK_JOINT) if len(names) else 0
            phi = float(pos[i])
            w = float(vel[i]) if len(vel) > i else None  # None: speed from angle steps
        except InputError as exc:
            self._log_once("malformed", f"crank_angle message ignored: {exc}")
            return
        except (ValueError, IndexError):
            self._log_once("malformed", f"message without joint {CRANK_JOINT!r} position ignored")
            return
        self._feed(t, phi, w)
        self._after_input(batch=False)

    def _on_crank_batch(self, msg) -> None:
        """Several readings (``crank_readings``; the CDR bytes, or a Float64MultiArray), fed in order; the
        samples are sent at the end of the message.

        What waits for the block (the latency a subscriber sees) is the dynamics and the publish only: the
        message's bytes go to the raw sinks (the in-process recorder) and its samples to the in-process
        consumers (the composed monitor) after the block is published, the crank bytes before the block's
        (the bag keeps their order). Under a quarter-core quota this is what decides whether a message's
        work fits in one CFS period (docs/benchmarks.md §7m)."""
        if isinstance(msg, (bytes, bytearray, memoryview)) and self.raw_sinks["crank_readings"]:
            self._raw_crank = bytes(msg)
        try:
            try:
                a = crank_batch_from_cdr(msg) if isinstance(msg, (bytes, bytearray, memoryview)) else parse_crank_batch(msg)
            except ValueError as exc:
                self._log_once("malformed", f"crank_readings message ignored: {exc}")
                return
            rows: list = []          # the message's samples, added to the batch at once (one add, not one a piece)
            data = a.tolist()
            n, i = len(data), 0
            run, wall = self.live.feed_run, time.monotonic()
            while i < n:
                i = run(data, i, wall)   # the readings the guard passes as they come, in one loop
                if i < n:                # the first that it does not (a fault, a restart): one by one
                    t, phi, w = data[i]
                    self._feed(t, phi, None if w != w else w, rows)   # NaN speed: from the angle steps
                    i += 1
            if n:
                self._last_stamp = data[-1][0]
            blocks, err = self.live.flush()     # the message's pieces, stepped in one call (LiveSim defer)
            rows.extend(blocks)
            if err:
                self._sim_failed(err, rows)
            self._add_rows(rows)
            self._after_input(batch=True)
        finally:
            self._release_raw_crank()   # no block this message (or a malformed one): recorded all the same

    def _release_raw_crank(self) -> None:
        """The crank message's bytes, as taken, to the raw sinks (once)."""
        data, self._raw_crank = self._raw_crank, None
        if data is not None:
            for sink in self.raw_sinks["crank_readings"]:
                sink(data)

    def _feed(self, t: float, phi: float, w: float | None, rows: list | None = None) -> None:
        """One reading into the dynamics; its samples to the batch (``rows`` given: collected there, in
        order, for :meth:`_add_rows` at the end of the message; a restart or a failed step adds or drops
        what was collected first, as a block never spans a restart)."""
        r = self.live.feed(t, phi, w, wall=time.monotonic(), defer=rows is not None)
        self._last_stamp = t
        if r.before and rows is not None:   # the message's earlier readings (deferred), stepped first
            rows.extend(r.before)
        d = r.decision
        if d.fault:
            self._log_once(d.fault, f"{d.fault}: {self.guard.last_fault_detail or d.detail}; "
                           + {"drop": "reading ignored", "resync": "dynamics restarted on the settled cycle",
                              "hold": "holding"}.get(d.action, ""))
        if r.restart is not None:
            self._add_rows(rows)
            self._flush()  # a block never spans a restart
            self.pub_events.publish(json_msg(r.restart.to_event()))
            self._restarted = True
        if rows is not None:
            rows.extend(r.blocks)
        else:
            for block in r.blocks:
                self._add(block)
        if r.error:
            self._sim_failed(r.error, rows)

    def _sim_failed(self, error: str, rows: list | None) -> None:
        """A failed step: logged; the samples collected and pending are dropped (the next reading restarts)."""
        self._log_once("sim_error", f"dynamics failed ({error}); restarting at the next reading")
        if rows is not None:
            rows.clear()
        self.batch.clear()

    def _add_rows(self, rows: list | None) -> None:
        """Add the collected samples as one block (and empty the list)."""
        if rows:
            self._add(rows[0] if len(rows) == 1 else np.concatenate(rows))
            rows.clear()

    def _after_input(self, batch: bool) -> None:
        """Once per message: the pending samples go out once they span ``block_max_delay_s`` of sample
        time (a batch, or a slow encoder's reading, at once: waiting for the next message would only add
        its period to the latency); diagnostics at once when the input's level changed."""
        self.lag.update(self._last_stamp, clock_now_s(self))
        if self.batch.pending:
            self._msgs_pending += 1
            if self._msgs_pending >= self.publish_every and (
                    batch or self.batch.pending_span(_I["time"]) >= self.block_delay):
                self._flush()
        self._feed_sinks()       # after the publish: the block does not wait for the in-process monitor
        now = time.monotonic()
        # the tail flush runs when the pending rows fall due, at the latest in a second (not at 50 Hz)
        self._flush_tick.at(min(self.batch.due_at(), now + 1.0))
        # also when the timer is overdue: an executor busy with a backlog of crank messages runs its
        # timers late, and the counts and the lag WARN must reach the demo and the bench anyway
        if self._restarted or self.guard.level(now) != self._last_level or now > self._diag_next + 0.5 * self._diag_period:
            self._restarted = False
            self._publish_diagnostics()

    # ----------------------------------------------------------------------------------- output
    def _add(self, block: np.ndarray) -> None:
        dropped = self.batch.dropped_nonfinite
        parts = self.batch.add(block, time.monotonic())
        if self.batch.dropped_nonfinite != dropped:
            self._log_once("nonfinite_output", "dynamics produced non-finite rows: dropped (never published)")
        self._send(parts)

    def _flush_if_old(self) -> None:
        if self.batch.due(time.monotonic()):
            self._flush()

    def _flush(self) -> None:
        self._send(self.batch.flush())

    def add_block_sink(self, sink) -> None:
        """Call ``sink(rows)`` with every crank message's samples (n × C, :data:`CHANNELS`), in order; in
        camshaft mode the flat rows (n × L·17, :class:`~valvetrain_twin.live_camshaft.CamshaftStepper`'s)."""
        self.batch.track_fresh = True
        self.block_sinks.append(sink)

    def _feed_sinks(self) -> None:
        """The samples added since the last call to the in-process consumers, in order (each once)."""
        if not self.block_sinks:
            return
        rows = self.batch.take_fresh()
        if rows is None:
            return
        for sink in self.block_sinks:
            try:
                sink(rows)
            except Exception as exc:  # noqa: BLE001 - a consumer's fault never stops the dynamics
                self._log_once("sink", f"in-process block consumer failed: {type(exc).__name__}: {exc}")

    def _send(self, parts: list) -> None:
        """Publish blocks, then give their bytes to the raw sinks (after the crank message's) and their rows to
        the in-process consumers; the newest sample to joint_states."""
        if not parts:
            return
        self._msgs_pending = 0
        raw = self.raw_sinks["valvetrain/samples"]
        cam = self.camshaft_file
        names = self.stepper.lobe_names if cam else ()
        sent = []
        for part in parts:
            # the message's bytes built here (contract.multiarray_to_cdr: ~20 µs for 2520 x 14 doubles, where
            # pack_block + rclpy's serialisation took ~300 µs), published as they are and given to the sinks
            data = (multiarray_to_cdr(lobe_major(part, len(names)), self._cam_labels) if cam
                    else multiarray_to_cdr(part, self._block_labels))
            self.pub_samples.publish(data)
            sent.append(data)
            self.samples_published += len(part)
            self.blocks_published += 1
        self._publish_joint_state(parts[-1][-1])
        self._release_raw_crank()
        for data in sent:
            for sink in raw:
                sink(data)
        self._feed_sinks()

    def _publish_joint_state(self, last: np.ndarray) -> None:
        """The newest sample to joint_states (at most at ``joint_states_rate_hz``)."""
        now = time.monotonic()
        if self.publish_js and now >= self._js_next:
            self._js_next = max(self._js_next + self._js_period, now)
            js = JointState()
            sec_to_stamp(float(last[_I["time"]]), js.header.stamp)
            if self.camshaft_file:
                self.pub_js.publish(self._camshaft_joint_state(last, js))
                return
            js.name = ["camshaft", "valve"]
            js.position = [float(last[_I["cam_angle"]]), float(last[_I["valve_lift"]])]
            js.velocity = [float(last[_I["cam_speed"]]), float(last[_I["valve_velocity"]])]
            js.effort = [float(last[_I["drive_torque"]]), float(last[_I["contact_force"]])]
            self.pub_js.publish(js)

    def _camshaft_joint_state(self, last: np.ndarray, js: JointState) -> JointState:
        """Camshaft mode: joint ``camshaft`` (drive angle θ_d [rad], ω [rad/s], shaft drive torque [N·m]) and
        one joint per lobe, named as the lobe (valve lift [m], velocity [m/s], contact force [N])."""
        st = self.stepper
        r = last.reshape(st.n_lobes, -1)
        sdt = len(CHANNELS) + 2
        js.name = ["camshaft", *st.lobe_names]
        js.position = [float(r[0, _I["cam_angle"]] + st.cam.offsets[0]), *map(float, r[:, _I["valve_lift"]])]
        js.velocity = [float(r[0, _I["cam_speed"]]), *map(float, r[:, _I["valve_velocity"]])]
        js.effort = [float(r[0, sdt]), *map(float, r[:, _I["contact_force"]])]
        return js

    def _derived(self) -> dict:
        """Derived quantities of the valvetrain in force (the stepper's own ``derived`` follows only at
        its next step after a change)."""
        if self._derived_cache is None:
            self._derived_cache = _derived_of(self._vt) or dict(self.stepper.derived)
        return self._derived_cache

    def _publish_derived(self) -> None:
        if self.camshaft_file:
            d = self.conf.derived()
            d.update(valve="camshaft", model="per lobe", spacing_deg=self.cfg["spacing_deg"],
                     spacing_rad=self.cfg["spacing_deg"] * DEG, config_file=str(self.config_path),
                     overrides=list(self.cfg["set"]), topic=CAMSHAFT_SAMPLES,
                     channel_label=channel_label(CAMSHAFT_CHANNELS),
                     channels=[{"name": n, "unit": u} for n, u in CAMSHAFT_CHANNELS])
            self.pub_derived.publish(json_msg(d))
            return
        d = dict(self._derived())
        d.update(valve=self.cfg["valve"], model=self.cfg["model"], spacing_deg=self.cfg["spacing_deg"],
                 spacing_rad=self.cfg["spacing_deg"] * DEG, config_file=str(self.config_path),
                 overrides=list(self.cfg["set"]), typed_overrides=dict(self._vt_over),
                 channel_label=channel_label(CHANNELS),
                 channels=[{"name": n, "unit": u} for n, u in CHANNELS])
        self.pub_derived.publish(json_msg(d))

    def _publish_diagnostics(self) -> None:
        self._diag_next = time.monotonic() + self._diag_period
        level, message, values = self.guard.status(time.monotonic())
        self._last_level = level
        dyn = {"model": self.cfg["model"], "valve": self.cfg["valve"], "spacing_deg": self.cfg["spacing_deg"],
               "samples_published": self.samples_published, "blocks_published": self.blocks_published,
               "nonfinite_rows_dropped": self.batch.dropped_nonfinite,
               # readers matched with the samples publisher (DDS endpoint matching, not the graph): the demo
               # starts the crank only when the recorder is among them, so that no first block is missed
               "samples_subscribers": self.pub_samples.get_subscription_count()}
        if self.camshaft_file:
            dyn.update(lobes=self.stepper.n_lobes, coupling_samples=self.conf.coupling_samples,
                       camshaft_config=str(self.config_path))
        dyn.update(self.live.status_values())
        n_err = self.guard.counts.get("sim_error", 0)
        if n_err != getattr(self, "_last_sim_errors", 0):
            self._last_sim_errors, self._sim_error_wall = n_err, time.monotonic()
        recent = time.monotonic() - getattr(self, "_sim_error_wall", -1e9) < 5.0
        dyn["sim_errors"] = n_err
        lag = self.lag.take_max()
        dyn["input_lag_ms"] = f"{1e3 * lag:.1f}" if math.isfinite(lag) else "n/a"
        dyn["input_lag_worst_ms"] = f"{1e3 * self.lag.worst_s:.1f}"
        dyn_level = "ERROR" if recent else self.lag.level(lag)
        dyn_msg = ("dynamics failed and resynchronised (last 5 s)" if recent
                   else f"running {lag:.2f} s behind the crank input (this machine is too busy for the twin: "
                        "its samples and alarms are that late)" if dyn_level == "WARN"
                   else "running")
        arr = diag_array([diag_status("sim_node: crank input", level, message, values),
                          diag_status("sim_node: dynamics", dyn_level, dyn_msg, dyn)],
                         stamp=self.get_clock().now().to_msg())
        self.pub_diag.publish(arr)

    def on_shutdown(self) -> None:
        if self._param_service is not None:
            self._param_service.destroy()
        self._flush()
        try:        # the final counts (samples and blocks published) for whoever listens to the end
            self._publish_diagnostics()
        except Exception:  # noqa: BLE001 - the context may already be shutting down
            pass
        bad = ", ".join(f"{k} {v}" for k, v in self.guard.counts.items() if v) or "none"
        self.get_logger().info(f"stopping: {self.samples_published} samples in {self.blocks_published} blocks; "
                               f"input faults: {bad}")


def _derived_of(vt) -> dict | None:
    """Derived quantities of a valvetrain (None when they cannot be computed: the stepper's are used)."""
    try:
        from ..dynamics.derived import derived_quantities

        return derived_quantities(vt)
    except Exception:  # noqa: BLE001 - fall back on the stepper's
        return None


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, args, name="sim_node")


if __name__ == "__main__":
    sys.exit(main())
