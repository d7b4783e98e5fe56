"""sim_node's typed valvetrain parameters over real DDS (issue 4 §2).

One ROS parameter per numeric leaf of ``valvetrains.<valve>`` (+ the event's rocker_ratio, lash_mm),
named by its YAML path, with unit and the loader's range in its descriptor; a runtime change is checked
by the same loader as the CLI, refused with its reason (old value kept) or applied from the next block
(derived re-latched). The pure logic (leaves, recorded ranges, units) is tested without DDS at the end.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from test_ros_params_bad import check_refusals, get_params, set_params
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX

EX = "valvetrains.exhaust"
PRELOAD = f"{EX}.springs.0.preload_n"
MASS = f"{EX}.valve.mass_kg"
F_SPRING, SEATED = CHANNEL_INDEX["spring_force_retainer"], CHANNEL_INDEX["seated"]


def _yaml(path: str):
    node = load_config(None)[0]
    for part in path.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def _describe(col, names):
    from rcl_interfaces.srv import DescribeParameters

    cli = col.node.create_client(DescribeParameters, "/sim_node/describe_parameters")
    assert col.spin(60, until=cli.service_is_ready)
    fut = cli.call_async(DescribeParameters.Request(names=list(names)))
    assert col.spin(20, until=fut.done)
    return {d.name: d for d in fut.result().descriptors}


def _list(col, prefix: str) -> list[str]:
    from rcl_interfaces.srv import ListParameters

    cli = col.node.create_client(ListParameters, "/sim_node/list_parameters")
    assert col.spin(60, until=cli.service_is_ready)
    fut = cli.call_async(ListParameters.Request(prefixes=[prefix], depth=0))
    assert col.spin(20, until=fut.done)
    return list(fut.result().result.names)


def _seated_spring_force(block) -> float:
    rows = block[block[:, SEATED] > 0.5]
    return float(np.median(rows[:, F_SPRING])) if len(rows) else math.nan


@pytest.mark.ros
def test_describe_change_and_refuse_typed_valvetrain_parameters(ros_env):
    from std_msgs.msg import Float64MultiArray, String

    from valvetrain_twin.ros.common import unpack_block

    col = Collector()
    sim = crank = None
    p0 = float(_yaml(PRELOAD))
    try:
        blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", lambda m: unpack_block(m)[0])
        derived = col.sub("valvetrain/derived", String, "latched", lambda m: json.loads(m.data))
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5})
        assert col.spin(60, until=lambda: col.node.count_publishers("valvetrain/samples") >= 1
                        or sim.poll() is not None)
        assert sim.poll() is None, output(sim)

        # describe: unit, YAML path, range of the loader
        names = _list(col, EX)
        assert PRELOAD in names and MASS in names and f"{EX}.spring_elements" in names
        assert len(names) >= 25
        d = _describe(col, [MASS, PRELOAD, f"{EX}.spring_elements", f"{EX}.springs.0.solid_length_mm",
                            "events.exhaust.lash_mm"])
        m = d[MASS]
        assert "[kg]" in m.description and MASS in m.description
        assert m.floating_point_range[0].from_value == 1e-4 and m.floating_point_range[0].to_value == 20.0
        assert ">= 0.0001 kg" in m.additional_constraints
        assert "[N]" in d[PRELOAD].description and "solid force" in d[PRELOAD].additional_constraints
        se = d[f"{EX}.spring_elements"]
        assert se.type == 2 and (se.integer_range[0].from_value, se.integer_range[0].to_value) == (1, 64)
        sl = d[f"{EX}.springs.0.solid_length_mm"]
        assert math.isinf(sl.floating_point_range[0].to_value) and "free_length_mm" in sl.additional_constraints
        assert "[mm]" in d["events.exhaust.lash_mm"].description
        assert get_params(col, "sim_node", [PRELOAD])[PRELOAD] == p0      # initial value from the YAML

        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1500.0, "duration": 60.0,
                                         "wait_for_subscribers": 1})
        assert col.spin(30, until=lambda: len(blocks) > 10 and derived), output(sim)
        sep0 = derived[-1][1]["qs_separation_speed_rpm"]

        # refused with the loader's (or rclpy's range) reason, the old value kept, the node running
        reasons = check_refusals(col, "sim_node", [
            ({MASS: -0.2}, "mass_kg"),                      # outside the descriptor range
            ({MASS: 0.0}, "out of range"),                  # below the lightest body (1e-4 kg)
            ({PRELOAD: 1300.0}, "solid force"),             # beyond the spring's solid force 1276 N
            ({PRELOAD: math.nan}, "preload_n"),
            ({PRELOAD: math.inf}, "finite"),
            ({PRELOAD: "600"}, "type"),
            ({f"{EX}.spring_elements": 0}, "spring_elements"),
            ({f"{EX}.springs.0.solid_length_mm": 90.0}, "solid_length_mm"),   # > free length
        ])
        assert sim.poll() is None, output(sim)

        # a valid change: applied from the next block, derived re-latched
        n_before = len(blocks)
        res = set_params(col, "sim_node", {PRELOAD: p0 + 100.0})
        assert res[0].successful, res[0].reason
        n_change = len(blocks)
        assert col.spin(30, until=lambda: len(blocks) > n_change + 10
                        and derived[-1][1].get("preload_n") == p0 + 100.0), output(sim)
        assert get_params(col, "sim_node", [PRELOAD])[PRELOAD] == p0 + 100.0
        assert sim.poll() is None
    finally:
        stop(crank, sim)
        col.close()
    log = output(sim)
    assert "Traceback" not in log
    assert len(reasons) == 8
    d_new = derived[-1][1]
    assert d_new["typed_overrides"] == {PRELOAD: p0 + 100.0}
    # the same derived quantities as the CLI's --set path (an independent load)
    from valvetrain_twin.dynamics import derived_quantities, load_valvetrain

    want = derived_quantities(load_valvetrain(load_config(None, [f"{PRELOAD}={p0 + 100.0!r}"])[0], "exhaust"))
    assert d_new["qs_separation_speed_rpm"] == pytest.approx(want["qs_separation_speed_rpm"], rel=1e-12)
    assert d_new["qs_separation_speed_rpm"] > sep0 + 50.0     # a stiffer preload holds the valve longer
    f = [_seated_spring_force(b) for _, b in blocks]
    f_old = [x for x in f[:max(n_before - 1, 1)] if math.isfinite(x)]
    f_new = [x for x in f[n_change + 1:] if math.isfinite(x)]
    assert f_old and f_new
    np.testing.assert_allclose(f_old, p0, atol=2.0)           # seated: spring force = preload
    np.testing.assert_allclose(f_new, p0 + 100.0, atol=2.0)
    # every block holds one valvetrain only (no block mixes the two preloads)
    for _, b in blocks:
        rows = b[b[:, SEATED] > 0.5, F_SPRING]
        assert len(rows) == 0 or np.ptp(rows) < 50.0


@pytest.mark.ros
def test_start_override_valve_switch_and_bad_start_value(ros_env):
    from std_msgs.msg import String

    from valvetrain_twin.dynamics import derived_quantities, load_valvetrain

    # a typed value given at start (-p / params file) is checked by the loader: one line, exit 2
    bad = spawn("sim", ros_env, {MASS: 25.0})
    try:
        bad.wait(60)
        out = output(bad)
    finally:
        stop(bad)
    assert bad.returncode == 2 and "mass_kg" in out and "Traceback" not in out, out

    col = Collector()
    sim = None
    try:
        derived = col.sub("valvetrain/derived", String, "latched", lambda m: json.loads(m.data))
        sim = spawn("sim", ros_env, {MASS: 0.25})
        assert col.spin(60, until=lambda: bool(derived) or sim.poll() is not None), output(sim)
        # same result as the CLI's --set path (independent load)
        data = load_config(None, [f"{MASS}=0.25"])[0]
        want = derived_quantities(load_valvetrain(data, "exhaust"))
        assert derived[-1][1]["m_rv_kg"] == pytest.approx(want["m_rv_kg"], rel=1e-12)
        assert get_params(col, "sim_node", [MASS])[MASS] == 0.25

        # a `set` item added later wins over the typed value at its path (the later write)
        res = set_params(col, "sim_node", {"set": [f"{MASS}=0.22"]})
        assert res[0].successful, res[0].reason
        assert get_params(col, "sim_node", [MASS])[MASS] == 0.22

        # a new valve: the declared parameters follow (nested intake pair appears, exhaust goes)
        res = set_params(col, "sim_node", {"valve": "intake"})
        assert res[0].successful, res[0].reason
        names = _list(col, "valvetrains")
        assert "valvetrains.intake.springs.1.preload_n" in names
        assert not any(n.startswith(EX) for n in names)
        n = len(derived)
        assert col.spin(20, until=lambda: len(derived) > n - 1 and derived[-1][1]["valve"] == "intake")
        want_i = derived_quantities(load_valvetrain(load_config(None, [f"{MASS}=0.22"])[0], "intake"))
        assert derived[-1][1]["preload_n"] == pytest.approx(want_i["preload_n"])
        res = set_params(col, "sim_node", {"valvetrains.intake.springs.1.preload_n": 200.0})
        assert res[0].successful, res[0].reason
        assert col.spin(20, until=lambda: derived[-1][1]["preload_n"] == pytest.approx(want_i["preload_n"] + 30.0))
        assert sim.poll() is None
    finally:
        stop(sim)
        col.close()
    assert "Traceback" not in output(sim)


# ------------------------------------------------------------------------------- without DDS
def test_leaves_units_and_ranges_follow_the_loader():
    from valvetrain_twin.config import check_number
    from valvetrain_twin.errors import ConfigError
    from valvetrain_twin import vt_params

    data = load_config(None)[0]
    for valve in ("exhaust", "intake"):
        _, leaves = vt_params.describe_leaves(data, valve)
        assert {lf.name for lf in leaves} == set(vt_params.numeric_leaves(data, valve))
        for lf in leaves:
            assert lf.checked, lf.name                    # every shipped leaf is read and checked
            assert lf.unit, lf.name
            # the recorded range is the loader's: a value just outside a static end is refused by it
            for end, open_, follows, step in ((lf.lo, lf.lo_open, lf.lo_follows, -1), (lf.hi, lf.hi_open,
                                                                                      lf.hi_follows, +1)):
                if end is None or follows:
                    continue
                outside = end if open_ else end + step * max(abs(end) * 1e-3, 1e-3)
                with pytest.raises(ConfigError):
                    check_number(outside, lf.name, lo=lf.lo, hi=lf.hi, lo_open=lf.lo_open, hi_open=lf.hi_open)
                bad = vt_params.with_values(data, {lf.name: outside})
                with pytest.raises(ConfigError):
                    from valvetrain_twin.dynamics import load_valvetrain
                    load_valvetrain(bad, valve)
    # units from the suffix agree with the loader's own unit strings
    assert vt_params.unit_of("stiffness_n_per_mm") == "N/mm"
    assert vt_params.unit_of("inertia_kg_m2") == "kg·m²"
    assert vt_params.unit_of("torsional_damping_n_m_s_per_rad") == "N·m·s/rad"
    assert vt_params.unit_of("blowdown_crank_deg") == "deg crank"
    assert vt_params.unit_of("preload_n") == "N"
    # dependent bounds are named, not frozen into a static range
    _, leaves = vt_params.describe_leaves(data, "intake")
    by = {lf.name: lf for lf in leaves}
    assert by["valvetrains.intake.springs.0.mean_diameter_mm"].lo_follows == "wire_diameter_mm"
    assert by["valvetrains.intake.springs.0.solid_length_mm"].hi_follows == "free_length_mm"
    assert by["valvetrains.intake.spring_elements"].integer
    # the ranges come from the schema: no checker is swapped in the loaders' globals
    from valvetrain_twin.cam import event as ev
    from valvetrain_twin.dynamics import params as pm
    assert not hasattr(pm, "check_number") and not hasattr(ev, "check_number")
    assert not hasattr(vt_params, "_recording_checks") and not hasattr(vt_params, "_RECORD_LOCK")
