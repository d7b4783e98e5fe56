"""Synthetic twin traffic for tests and benchmarks of the recorder and the bag analysis (no ROS).

Builds rosbags message objects of the contract topics from a simple kinematic valvetrain: a
cycloidal valve lift (the paper's eq. 12, x = h·[φ/β − sin(2πφ/β)/(2π)] up and mirrored down)
plus, above a chosen speed, an imposed "float" window where ``contact_lost`` is 1 — so that a bag
with known events exists before the dynamics and monitor layers are available. It is a test
fixture, not a model: the physics of the twin is in ``valvetrain_twin.dynamics``.

Not shipped (it was ``valvetrain_twin/benchmarks/_synthetic_bags.py``; ``record/`` holds storage only). Tests
import it as ``benchmarks._synthetic_bags`` (test/conftest.py puts the repository on ``sys.path``),
benchmarks after ``sys.path.insert(0, REPO)`` as bench_verdicts.py does for ``benchmarks._load``.
"""

from __future__ import annotations

import json
import math
from typing import Iterator

import numpy as np

from valvetrain_twin.contract import CHANNEL_INDEX, CHANNELS, CRANK_JOINT, N_CHANNELS, channel_label
from valvetrain_twin.record.bag import BagWriter, typestore
from valvetrain_twin.units import DEG, MM, engine_rpm_to_cam_rad_s

CI = CHANNEL_INDEX


def lift_law(phi: np.ndarray, h: float = 12 * MM, open_deg: float = 100.0, dur_deg: float = 120.0):
    """Valve lift [m], velocity [m/rad], acceleration [m/rad²] against cam angle φ [rad] (mod 2π):
    a rise of ``dur/2`` and a fall of ``dur/2`` cam degrees, each cycloidal (paper eq. 12–14)."""
    beta = 0.5 * dur_deg * DEG
    u = np.mod(phi - open_deg * DEG, 2 * np.pi)
    x = np.zeros_like(u)
    xp = np.zeros_like(u)
    xpp = np.zeros_like(u)
    up = u < beta
    dn = (u >= beta) & (u < 2 * beta)
    s = u[up] / beta
    x[up] = h * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    xp[up] = h / beta * (1 - np.cos(2 * np.pi * s))
    xpp[up] = 2 * np.pi * h / beta**2 * np.sin(2 * np.pi * s)
    s = (u[dn] - beta) / beta
    x[dn] = h * (1 - (s - np.sin(2 * np.pi * s) / (2 * np.pi)))
    xp[dn] = -h / beta * (1 - np.cos(2 * np.pi * s))
    xpp[dn] = -2 * np.pi * h / beta**2 * np.sin(2 * np.pi * s)
    return x, xp, xpp


def sample_blocks(rpm_start: float = 600.0, rpm_end: float | None = None, duration: float = 2.0,
                  spacing_deg: float = 0.5, block_samples: int = 144, float_rpm: float = 1e9,
                  t0: float = 0.0) -> Iterator[np.ndarray]:
    """Blocks (n x N_CHANNELS) of samples at uniform cam spacing, engine speed ramping linearly in time
    from ``rpm_start`` to ``rpm_end``; cycles faster than ``float_rpm`` get a float window (contact
    lost for 10° after the lift peak, lift held above the kinematic lift)."""
    rpm_end = rpm_start if rpm_end is None else rpm_end
    dth = spacing_deg * DEG
    w0, w1 = engine_rpm_to_cam_rad_s(rpm_start), engine_rpm_to_cam_rad_s(rpm_end)
    # θ(t) = w0 t + (w1-w0) t²/(2T): sample angles k·dθ -> times by solving the quadratic
    total = w0 * duration + 0.5 * (w1 - w0) * duration
    n_total = int(total / dth)
    k = 0
    while k < n_total:
        kk = np.arange(k + 1, min(k + 1 + block_samples, n_total + 1))
        th = kk * dth
        a = 0.5 * (w1 - w0) / duration
        t = th / w0 if abs(a) < 1e-12 else (-w0 + np.sqrt(w0 * w0 + 4 * a * th)) / (2 * a)
        w = w0 + (w1 - w0) * t / duration
        x, xp, xpp = lift_law(th)
        b = np.zeros((kk.size, N_CHANNELS))
        b[:, CI["time"]] = t0 + t
        b[:, CI["cam_angle"]] = th
        b[:, CI["cam_speed"]] = w
        b[:, CI["kinematic_lift"]] = x
        b[:, CI["valve_lift"]] = x
        b[:, CI["valve_velocity"]] = w * xp
        b[:, CI["valve_acceleration"]] = w * w * xpp
        k_spring, m, f0 = 60e3, 0.3, 250.0
        fc = f0 + k_spring * x + m * w * w * xpp
        rpm = w * 2 / (2 * np.pi) * 60
        phi = np.mod(th - 100 * DEG, 2 * np.pi)
        lost = (rpm > float_rpm) & (phi > 60 * DEG) & (phi < 70 * DEG)
        b[:, CI["contact_force"]] = np.where(lost, 0.0, np.maximum(fc, 0.0))
        b[:, CI["valve_lift"]] = np.where(lost, x + 0.2 * MM, x)
        b[:, CI["contact_lost"]] = lost.astype(float)
        b[:, CI["seated"]] = (x <= 0).astype(float)
        b[:, CI["seat_force"]] = np.where(x <= 0, f0, 0.0)
        b[:, CI["spring_force_retainer"]] = f0 + k_spring * x
        b[:, CI["spring_force_seat"]] = f0 + k_spring * x
        b[:, CI["drive_torque"]] = fc * xp
        yield b
        k = int(kk[-1])


def _stamp(t: float):
    Time = typestore().types["builtin_interfaces/msg/Time"]
    sec = int(math.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def block_msg(block: np.ndarray):
    """``std_msgs/msg/Float64MultiArray`` (rosbags object) of a block, layout per the contract."""
    T = typestore().types
    n, c = block.shape
    layout = T["std_msgs/msg/MultiArrayLayout"](
        dim=[T["std_msgs/msg/MultiArrayDimension"](label="sample", size=n, stride=n * c),
             T["std_msgs/msg/MultiArrayDimension"](label=channel_label(CHANNELS), size=c, stride=c)],
        data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.ascontiguousarray(block).ravel())


def joint_state_msg(t: float, names, pos, vel, eff=()):
    T = typestore().types
    hdr = T["std_msgs/msg/Header"](stamp=_stamp(t), frame_id="")
    return T["sensor_msgs/msg/JointState"](header=hdr, name=list(names), position=np.asarray(pos, float),
                                           velocity=np.asarray(vel, float), effort=np.asarray(eff, float))


def string_msg(obj) -> object:
    return typestore().types["std_msgs/msg/String"](data=json.dumps(obj))


def twin_messages(rpm_start: float = 600.0, rpm_end: float | None = None, duration: float = 2.0,
                  spacing_deg: float = 0.5, block_samples: int = 144, float_rpm: float = 1e9,
                  crank_rate_hz: float = 200.0, t0: float = 1.7e9):
    """``(topic, t_ns, rosbags message)`` of a synthetic run in time order: derived (once),
    crank_angle at ``crank_rate_hz``, one sample block + joint state per block."""
    derived = {"omega_n_rad_s": 2 * math.pi * 600.0, "f_n_hz": 600.0, "surge_hz": 450.0,
               "qs_separation_speed_rpm": float_rpm if float_rpm < 1e9 else None, "model": "synthetic",
               "channels": [n for n, _ in CHANNELS], "spacing_deg": spacing_deg}
    out = [("valvetrain/derived", int(t0 * 1e9), string_msg(derived))]
    next_crank = t0
    for b in sample_blocks(rpm_start, rpm_end, duration, spacing_deg, block_samples, float_rpm, t0):
        t_end = float(b[-1, CI["time"]])
        while next_crank <= t_end:
            i = min(int(np.searchsorted(b[:, CI["time"]], next_crank)), len(b) - 1)
            out.append(("crank_angle", int(next_crank * 1e9),
                        joint_state_msg(next_crank, [CRANK_JOINT], [2 * b[i, CI["cam_angle"]]],
                                        [2 * b[i, CI["cam_speed"]]])))
            next_crank += 1.0 / crank_rate_hz
        t_ns = int(t_end * 1e9) + 1000  # received just after the last sample of the block
        out.append(("valvetrain/samples", t_ns, block_msg(b)))
        last = b[-1]
        out.append(("valvetrain/joint_states", t_ns,
                    joint_state_msg(t_end, ["camshaft", "valve"], [last[CI["cam_angle"]], last[CI["valve_lift"]]],
                                    [last[CI["cam_speed"]], last[CI["valve_velocity"]]],
                                    [last[CI["drive_torque"]], last[CI["contact_force"]]])))
    out.sort(key=lambda r: r[1])
    return out


def write_synthetic_bag(path, messages=None, **writer_kw):
    """Write ``messages`` (default :func:`twin_messages`) to a new bag; returns the BagWriter (closed)."""
    msgs = twin_messages() if messages is None else messages
    with BagWriter(path, **writer_kw) as w:
        w.add_contract_topics()
        for topic, t, m in msgs:
            w.write_msg(topic, t, m)
    return w


# ----------------------------------------------------------------------------- camshaft bags (issue 16 §2)

#: a 3-lobe camshaft on the shipped engine (as test/test_ros_camshaft.py's): c5_exhaust's spring weakened
#: (preload 150 N instead of 550 N: its quasi-static separation speed falls far below 2100 rpm)
CAMSHAFT_YAML = """\
base_config: {base}
camshaft:
  model: 1dof
  drive: {{position_mm: 0.0}}
  shaft: {{shear_modulus_gpa: 80.0, density_kg_m3: 7850.0, diameter_mm: 60.0, damping_ratio: 0.02}}
  lobe_defaults: {{inertia_kg_m2: 3.5e-4}}
  lobes:
    c1_exhaust: {{cylinder: 1, valvetrain: exhaust, position_mm: 110.0}}
    c1_intake:  {{cylinder: 1, valvetrain: intake,  position_mm: 190.0}}
    c5_exhaust: {{cylinder: 5, valvetrain: exhaust, position_mm: 930.0{weak}}}
"""
WEAK_SPRING = (", overrides: {springs: [{rate_n_per_mm: 29.0, preload_n: 150.0, free_length_mm: 85.0, "
               "solid_length_mm: 41.0, mass_kg: 0.114}]}")


def camshaft_file(folder, weak: bool = True):
    """Write the 3-lobe camshaft file (:data:`CAMSHAFT_YAML`, ``weak``: c5_exhaust's spring weakened) to
    ``folder``; returns its path."""
    from pathlib import Path

    base = Path(__file__).resolve().parent.parent / "config" / "dmu_engine.yaml"
    p = Path(folder) / "cam3.yaml"
    p.write_text(CAMSHAFT_YAML.format(base=base, weak=WEAK_SPRING if weak else ""))
    return p


def camshaft_block_msg(block: np.ndarray, lobes):
    """``std_msgs/msg/Float64MultiArray`` (rosbags object) of a ``camshaft/samples`` block (L x N x C),
    the layout of ``ros.common.pack_camshaft_block``."""
    from valvetrain_twin.contract import CAMSHAFT_CHANNELS

    T = typestore().types
    L, n, c = block.shape
    D = T["std_msgs/msg/MultiArrayDimension"]
    layout = T["std_msgs/msg/MultiArrayLayout"](
        dim=[D(label=",".join(lobes), size=L, stride=L * n * c), D(label="sample", size=n, stride=n * c),
             D(label=channel_label(CAMSHAFT_CHANNELS), size=c, stride=c)], data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=np.ascontiguousarray(block, np.float64).ravel())


def camshaft_messages(cam_file, rpm_start: float = 1200.0, rpm_end: float | None = None, duration: float = 1.0,
                      spacing_deg: float = 1.0, block_deg: float = 10.0, crank_rate_hz: float = 500.0,
                      t0: float = 1.7e9, live_monitor: bool = True, speed_quantum: float = 5e-3, hold_s: float = 0.0):
    """``(topic, t_ns, rosbags message)`` of a run of sim_node's camshaft mode, without ROS: the camshaft of
    ``cam_file`` through sim_node's own ``CamshaftStepper`` (settled start at ``rpm_start``, then the drive
    speed ramping linearly in time to ``rpm_end`` over ``duration`` s, then held there ``hold_s`` s), one ``camshaft/samples`` block per ``block_deg`` drive
    degrees, ``valvetrain/derived`` as sim_node's, ``crank_angle`` at ``crank_rate_hz``, and (``live_monitor``)
    the events monitor_node ``camshaft_mode`` would publish (a StreamMonitor per lobe, tagged)."""
    from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper, lobe_major

    cc = CamshaftConfig(str(cam_file), spacing_deg=spacing_deg)
    st = CamshaftStepper(cc.camshaft, speed_quantum=speed_quantum)
    names = st.lobe_names
    derived = cc.derived()
    rpm_end = rpm_start if rpm_end is None else rpm_end
    w0, w1 = engine_rpm_to_cam_rad_s(rpm_start), engine_rpm_to_cam_rad_s(rpm_end)
    st.reset_settled(0.0, w0, t0)
    out = [("valvetrain/derived", int(t0 * 1e9), string_msg(derived))]
    mons = {}
    if live_monitor:
        from valvetrain_twin.monitor import StreamMonitor, cam_orders_from_derived

        for info in derived["lobes"]:
            m = StreamMonitor(clock=None)
            m.set_derived(info)
            m.set_cam_orders(*cam_orders_from_derived(info))
            mons[info["lobe"]] = (m, info)
    a = 0.5 * (w1 - w0) / duration
    total = w0 * duration + a * duration * duration
    th_prev, t_prev = 0.0, 0.0
    next_crank = t0
    k = 0
    from valvetrain_twin.contract import CAMSHAFT_CHANNELS

    end = total + w1 * hold_s

    def at(tt):       # drive angle [rad] and speed [rad/s] at run time tt [s]
        if tt <= duration:
            return w0 * tt + a * tt * tt, w0 + 2 * a * tt
        return total + w1 * (tt - duration), w1

    while th_prev < end - 1e-9:
        k += 1
        th = min(end, k * block_deg * DEG)
        if th <= total:
            t = th / w0 if abs(a) < 1e-12 else (-w0 + math.sqrt(w0 * w0 + 4 * a * th)) / (2 * a)
        else:
            t = duration + (th - total) / w1
        w = at(t)[1]
        while next_crank <= t0 + t:
            thc, wc = at(next_crank - t0)
            out.append(("crank_angle", int(next_crank * 1e9),
                        joint_state_msg(next_crank, [CRANK_JOINT], [2 * thc], [2 * wc])))
            next_crank += 1.0 / crank_rate_hz
        rows = st.advance(th, w, t0 + t)
        th_prev, t_prev = th, t
        if rows.shape[0] == 0:
            continue
        blk = lobe_major(rows, len(names))
        t_ns = int((t0 + t) * 1e9) + 1000
        out.append(("camshaft/samples", t_ns, camshaft_block_msg(blk, names)))
        for j, name in enumerate(names):
            if name not in mons:
                continue
            m, info = mons[name]
            for e in m.feed(blk[j], CAMSHAFT_CHANNELS):
                d = e.to_dict()
                d.update(lobe=name, cylinder=info.get("cylinder"), valvetrain=info.get("valvetrain"))
                d["summary"] = f"{name}: {d['summary']}"
                out.append(("valvetrain/events", t_ns + 1, string_msg(d)))
    for name, (m, info) in mons.items():
        for e in m.finish():
            d = e.to_dict()
            d.update(lobe=name, cylinder=info.get("cylinder"), valvetrain=info.get("valvetrain"))
            out.append(("valvetrain/events", int((t0 + t_prev) * 1e9) + 2000, string_msg(d)))
    out.sort(key=lambda r: r[1])
    return out
