"""The parameters of ``crank_publisher`` (the mock crank encoder) as one table: names, defaults, ranges
and descriptions, ROS-free. The node declares them from it, :func:`valvetrain_twin.crank_profile.build_profile`
takes its defaults from it, and ``config/crank_publisher.yaml`` lists the same values
(``test/test_defaults.py`` keeps the three equal, and ``config/twin.yaml``'s section to its declared
overrides). Speeds in engine rpm, times in profile seconds unless named wall.
"""

from __future__ import annotations

from .schema import NodeParam, node_defaults

#: the speed profiles crank_publisher knows
PROFILE_NAMES = ("constant", "ramp", "sweep", "steps", "csv")

_P = NodeParam
CRANK_PARAMS: dict[str, NodeParam] = {p.name: p for p in (
    _P("rate_hz", 1000.0, "encoder readings per second [Hz, wall time]", 1.0, 20000.0),
    _P("readings_per_message", 1, "readings a message: 1 = crank_angle (sensor_msgs/JointState), N > 1 = "
       "crank_readings (std_msgs/Float64MultiArray, N x 3), a message every N readings", 1, 1000),
    _P("profile", "sweep", "speed profile: " + " | ".join(PROFILE_NAMES),
       constraints="one of " + ", ".join(PROFILE_NAMES)),
    # speeds: idle (idle_speed_rpm 700 of config/dmu_engine.yaml) up to past its 2300 rpm overspeed
    _P("rpm", 1500.0, "constant: engine speed [rpm]", 0.0, 10000.0),
    _P("low_rpm", 700.0, "ramp/sweep: start / low engine speed [rpm]", 0.0, 10000.0),
    _P("high_rpm", 2600.0, "ramp/sweep: end / high engine speed [rpm]", 0.0, 10000.0),
    _P("period_s", 40.0, "sweep: duration of one up/down cycle [s]", 0.01, 1e6),
    _P("ramp_s", 30.0, "ramp: ramp time [s]", 0.01, 1e6),
    _P("hold_s", 0.0, "ramp: hold at start / sweep: hold at the top [s]", 0.0, 1e6),
    _P("cycles", 1, "sweep: number of up/down cycles", 1, 100000),
    _P("steps_rpm", [700.0, 1200.0, 1800.0, 2100.0, 2300.0], "steps: engine speeds [rpm]", array_type="double"),
    _P("step_s", 5.0, "steps: time at each speed [s]", 0.01, 1e6),
    _P("transition_s", 0.5, "steps: linear change between steps [s]", 0.001, 1e6),
    _P("csv_path", "", "csv: speed trace with columns time_s,engine_rpm"),
    _P("fluctuation_orders", [3.0, 6.0], "torsional fluctuation orders [per crank rev] (firing orders of a "
       "4-stroke in-line six)", array_type="double"),
    _P("fluctuation_amplitudes_deg", [0.15, 0.05], "fluctuation amplitude per order [deg crank]", array_type="double"),
    # imperfections (all off)
    _P("noise_deg", 0.0, "Gaussian angle noise, std [deg crank]", 0.0, 360.0),
    _P("jitter_s", 0.0, "sample-instant jitter, full width [s]", 0.0, 1.0),
    _P("drop_prob", 0.0, "probability of dropping a message", 0.0, 0.99),
    _P("stall_at_s", 0.0, "stall start [s of profile time]", 0.0, 1e9),
    _P("stall_s", 0.0, "stall length [s] (0: no stall)", 0.0, 1e9),
    _P("stall_mode", "freeze", "stall: 'freeze' (angle held, speed 0) or 'silent' (no messages)"),
    _P("jump_at_s", 0.0, "angle jump instant [s of profile time]", 0.0, 1e9),
    _P("jump_deg", 0.0, "angle jump [deg crank], negative = back (0: none)", -1e6, 1e6),
    _P("nan_at_s", 0.0, "first NaN message [s of profile time]", 0.0, 1e9),
    _P("nan_count", 0, "number of NaN messages (0: none)", 0, 1000000),
    # time and start
    _P("time_scale", 1.0, "profile seconds per wall second", 0.01, 100.0),
    _P("duration", 0.0, "exit after this much profile time [s] (0: run until stopped)", 0.0, 1e9),
    _P("publish_clock", True, "publish /clock (rosgraph_msgs/Clock) for use_sim_time"),
    _P("clock_rate_hz", 100.0, "/clock publication rate [Hz, wall]", 1.0, 10000.0),
    _P("wait_for_subscribers", 0, "hold t=0 until this many crank_angle subscribers", 0, 100),
    _P("wait_timeout_s", 10.0, "give up waiting for subscribers after [s wall]", 0.0, 3600.0),
    _P("seed", 0, "random seed of the imperfections", 0, 2**31 - 1),
    _P("catch_up_s", 0.5, "a late wake-up publishes the readings of the instants it missed, up to this far "
       "back [s wall]; older ones are skipped and counted", 0.0, 10.0),
)}
del _P

#: the parameters that are arguments of build_profile (one to one)
PROFILE_KEYS = ("rpm", "low_rpm", "high_rpm", "period_s", "ramp_s", "hold_s", "cycles", "steps_rpm", "step_s",
                "transition_s", "csv_path")
#: the parameters that are fields of Imperfections (one to one)
IMPERFECTION_KEYS = ("noise_deg", "jitter_s", "drop_prob", "stall_at_s", "stall_s", "stall_mode", "jump_at_s",
                     "jump_deg", "nan_at_s", "nan_count")


def crank_defaults() -> dict:
    """{parameter: default} of crank_publisher."""
    return node_defaults(CRANK_PARAMS)
