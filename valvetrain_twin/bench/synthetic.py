"""Synthetic bench recordings for tests and benchmarks: the twin's own model output written as a DAQ
would write it (MDF4 with asammdf, TDMS with npTDMS, CSV), with sensor noise, encoder jitter and a
missing tooth. A test fixture, not a measurement: it lets ``import``, ``compare`` and ``calibrate``
be checked against a known truth.

The truth (:func:`model_truth`): the engine speed profile rpm(t) [engine rpm] integrated to the cam
angle θ(t) on the DAQ's time base; the Stepper of the config advanced every ``step_cam_deg`` at
ω(t) (fine grid ``spacing_deg``); every channel sampled at θ(t_i) by linear interpolation of that
grid. Channels (SI inside, written in the units named in :data:`FILE_UNITS`):

* ``CrankAngle`` crank angle, wrapped at 720°, quantised to ``angle_lsb_deg`` (an encoder counter);
* ``EncA`` tooth pulses of a ``teeth``-tooth crank wheel (0/5 V, edges ramped over ``edge_deg`` as
  after the DAQ's anti-alias filter), each edge displaced by N(0, ``jitter_deg``), the teeth in
  ``missing`` (crank-wheel tooth numbers counted from the file start) absent, and so are the teeth
  ``gap`` of every revolution (tooth k at crank angle k·360/teeth: a 60-2 wheel is gap=(58, 59)); ``EncZ`` once per
  crank revolution at crank angle ``index_crank_deg`` (mod 360);
* ``Lift``, ``Acc``, ``F_Spring`` valve lift, acceleration, spring force at the seat, each + Gaussian noise;
* ``n_Mot`` engine speed at ``slow_hz`` (another rate, another group / channel time base);
* ``p_Cyl`` a smooth cylinder-pressure-like trace (a Wiebe-free Gaussian bump at firing TDC: only
  for the extra-column path, not physics).
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass

import numpy as np

from ..contract import CHANNEL_INDEX as CI

TWO_PI = 2.0 * math.pi
FILE_UNITS = {"CrankAngle": "°", "EncA": "V", "EncZ": "V", "Lift": "mm", "Acc": "g", "F_Spring": "kN",
              "n_Mot": "1/min", "p_Cyl": "bar"}
G = 9.80665


@dataclass
class Recording:
    t: np.ndarray                 # s, DAQ time base (fast channels)
    channels: dict[str, np.ndarray]   # fast channels, in FILE_UNITS
    t_slow: np.ndarray
    slow: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]  # SI at the DAQ samples: cam_angle (unwrapped), valve_lift, valve_acceleration, ...
    index_crank_deg: float
    first_index_crank_deg: float  # crank angle (0..720) of the first index pulse in the file
    start_time_s: float = 1.7e9


def model_truth(config: str, valve: str, rpm, duration: float, fs: float, overrides=None, model: str = "1dof",
                spacing_deg: float = 0.1, step_cam_deg: float = 2.0, crank0_deg: float = 0.0):
    """(t, θ_cam(t) unwrapped, dict of SI channels at t) of the model driven by ``rpm`` (a number or
    a function of t [s] -> engine rpm) on the time base t = i/fs, i < duration·fs."""
    from ..config import load_config
    from ..dynamics import Stepper, load_valvetrain

    cfg, _ = load_config(config, overrides)
    vt = load_valvetrain(cfg, valve)
    f = rpm if callable(rpm) else (lambda _t, r=float(rpm): np.full_like(np.asarray(_t, float), r))
    t = np.arange(int(round(duration * fs))) / fs
    w = np.asarray(f(t), float) * math.pi / 60.0          # cam rad/s = engine rpm * 2π/60 / 2
    th = math.radians(crank0_deg) / 2 + np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) / fs)])
    st = Stepper(vt, model, spacing_deg, speed_quantum=0.0)
    st.reset(th[0], w[0], 0.0)
    ends = np.arange(th[0] + math.radians(step_cam_deg), th[-1] + math.radians(step_cam_deg), math.radians(step_cam_deg))
    rows = []
    for a in ends:
        tj = float(np.interp(a, th, t))
        rows.append(st.advance(a, float(np.interp(tj, t, w)), tj))
    R = np.vstack([r for r in rows if r.size])
    out = {}
    for ch in ("valve_lift", "valve_velocity", "valve_acceleration", "kinematic_lift", "spring_force_seat",
               "contact_lost", "contact_force"):
        out[ch] = np.interp(th, R[:, CI["cam_angle"]], R[:, CI[ch]])
    out["cam_angle"], out["cam_speed"] = th, w
    return t, th, out, R


def make_recording(config: str, valve: str, rpm=2000.0, duration: float = 0.5, fs: float = 50e3, *, overrides=None,
                   seed: int = 1, lift_noise_mm: float = 0.002, acc_noise_g: float = 5.0, force_noise_kn: float = 0.002,
                   teeth: int = 60, missing=(17,), gap=(), jitter_deg: float = 0.02, edge_deg: float = 1.0,
                   index_crank_deg: float = 3.0, angle_lsb_deg: float = 0.1, slow_hz: float = 100.0,
                   crank0_deg: float = 30.0, model: str = "1dof", truth_spacing_deg: float = 0.1) -> Recording:
    """A DAQ-like recording of the model (module docstring)."""
    rng = np.random.default_rng(seed)
    t, th, tr, _ = model_truth(config, valve, rpm, duration, fs, overrides, model, spacing_deg=truth_spacing_deg,
                               crank0_deg=crank0_deg)
    phi = 2.0 * np.degrees(th)                             # crank deg, unwrapped
    ch = {}
    ch["CrankAngle"] = np.mod(np.floor(phi / angle_lsb_deg) * angle_lsb_deg, 720.0)
    pitch = 360.0 / teeth
    j = np.floor((phi + pitch / 4) / pitch).astype(np.int64)       # tooth whose window holds phi
    j0, j1 = int(j.min()), int(j.max())
    eps = rng.normal(0.0, jitter_deg, j1 - j0 + 2)
    a = j * pitch + eps[j - j0]
    up = np.clip((phi - a) / edge_deg + 0.5, 0, 1)
    down = np.clip((phi - a - pitch / 2) / edge_deg + 0.5, 0, 1)
    lvl = 5.0 * (up - down)
    miss = np.isin(j - j0, np.asarray(missing, dtype=np.int64)) | np.isin(np.mod(j, teeth), np.asarray(gap, dtype=np.int64))
    lvl[miss] = 0.0
    ch["EncA"] = lvl
    u = np.mod(phi - index_crank_deg + 180.0, 360.0) - 180.0            # crank deg from the nearest index angle
    ch["EncZ"] = 5.0 * (np.clip(u / edge_deg + 0.5, 0, 1) - np.clip((u - 3.0) / edge_deg + 0.5, 0, 1))
    ch["Lift"] = tr["valve_lift"] * 1e3 + rng.normal(0.0, lift_noise_mm, t.size)
    ch["Acc"] = tr["valve_acceleration"] / G + rng.normal(0.0, acc_noise_g, t.size)
    ch["F_Spring"] = tr["spring_force_seat"] * 1e-3 + rng.normal(0.0, force_noise_kn, t.size)
    cr = np.mod(phi + 360.0, 720.0) - 360.0
    ch["p_Cyl"] = 1.0 + 140.0 * np.exp(-0.5 * (cr / 25.0) ** 2)
    ts = np.arange(0.0, t[-1], 1.0 / slow_hz)
    slow = {"n_Mot": np.interp(ts, t, tr["cam_speed"]) * 2 * 60 / TWO_PI}
    # the first index pulse in the file: the first crank angle ≡ index (mod 360) after the start
    first = index_crank_deg + 360.0 * math.ceil((phi[0] - index_crank_deg) / 360.0)
    return Recording(t, ch, ts, slow, tr, index_crank_deg, float(np.mod(first, 720.0)))


def write_mdf4(rec: Recording, path) -> None:
    """Write ``rec`` as ASAM MDF 4.10 with asammdf's writer: fast channels in one group, n_Mot in another."""
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.datetime.fromtimestamp(rec.start_time_s, tz=datetime.timezone.utc)
    mdf.append([Signal(v.astype(np.float64 if k != "CrankAngle" else np.float32), rec.t, name=k, unit=FILE_UNITS[k])
                for k, v in rec.channels.items()], comment="fast")
    mdf.append([Signal(v, rec.t_slow, name=k, unit=FILE_UNITS[k]) for k, v in rec.slow.items()], comment="slow")
    mdf.save(str(path), overwrite=True)
    mdf.close()


def write_tdms(rec: Recording, path, segment: int = 20000) -> None:
    """Write ``rec`` as TDMS with npTDMS's TdmsWriter, in segments as a LabVIEW logger streams them:
    group Fast (waveform timing wf_increment = 1/fs), group Slow (n_Mot)."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    t0 = np.datetime64(int(rec.start_time_s * 1e6), "us")
    dt = float(rec.t[1] - rec.t[0])
    with TdmsWriter(str(path)) as w:
        for a in range(0, rec.t.size, segment):
            objs = [RootObject({"name": "valvetrain bench (synthetic)"}), GroupObject("Fast")]
            for k, v in rec.channels.items():
                props = {"unit_string": FILE_UNITS[k], "wf_increment": dt, "wf_start_time": t0, "wf_start_offset": 0.0}
                objs.append(ChannelObject("Fast", k, np.ascontiguousarray(v[a:a + segment]), properties=props))
            w.write_segment(objs)
        ds = float(rec.t_slow[1] - rec.t_slow[0])
        w.write_segment([GroupObject("Slow")] + [
            ChannelObject("Slow", k, v, properties={"unit_string": FILE_UNITS[k], "wf_increment": ds,
                                                    "wf_start_time": t0, "wf_start_offset": 0.0})
            for k, v in rec.slow.items()])


def write_csv(rec: Recording, path, columns=("CrankAngle", "Lift", "Acc")) -> None:
    """Write the fast channels ``columns`` with a ``t [s]`` column, units in the header (``name [unit]``)."""
    head = ["t [s]"] + [f"{c} [{FILE_UNITS[c]}]" for c in columns]
    data = np.column_stack([rec.t] + [rec.channels[c] for c in columns])
    np.savetxt(str(path), data, delimiter=",", header=",".join(head), comments="", fmt="%.9g", encoding="utf-8")
