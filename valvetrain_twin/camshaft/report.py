"""Per-lobe and whole-shaft summary of a camshaft run (``valvetrain-twin simulate --camshaft``).

Keys name their quantity and unit. Per lobe: the valve-event numbers of
:func:`valvetrain_twin.dynamics.batch.summarize` (the single-valve ``simulate``'s, on the lobe's own
crank angle: 0 = its cylinder's firing TDC) with ``peak_drive_torque_n_m`` renamed to
``peak_lobe_torque_n_m`` (the lobe's load torque F_c·x'(θ) on the shaft), and the shaft twist at the lobe.
"""

from __future__ import annotations

import math

import numpy as np

from ..dynamics.batch import summarize
from ..dynamics.derived import derived_quantities

#: summarize() keys reported per lobe
LOBE_KEYS = ("peak_lift_mm", "float", "float_total_cam_deg", "float_ranges_crank_deg", "min_contact_force_n",
             "seatings_per_cycle", "bounces_per_cycle", "max_rebound_height_m", "seating_velocity_m_s",
             "peak_spring_force_n", "peak_acceleration_m_s2")


def camshaft_summary(res, coupling_samples: int = 1, spacing_deg: float | None = None) -> dict:
    """dict: ``run`` (speed, settling), ``shaft`` (eigenfrequencies, drive torque, largest twist) and
    ``lobes`` (one dict per lobe, in config order)."""
    b = res.block
    derived: dict = {}
    lobes = []
    for j, lb in enumerate(res.lobes):
        key = id(lb.vt)
        if key not in derived:
            derived[key] = derived_quantities(lb.vt)
        s = b.lobes[j]
        summ = summarize(s, derived[key])
        tw = np.degrees(b.twist[j]) if b.twist.size else np.zeros(s.shape[0])
        row = {"lobe": lb.name, "cylinder": lb.cylinder, "valvetrain": lb.valve, "model": lb.model,
               "phase_cam_deg": math.degrees(lb.offset), "position_mm": lb.position * 1e3}
        row.update({k: summ[k] for k in LOBE_KEYS})
        row["peak_lobe_torque_n_m"] = float(s[:, _col("drive_torque")].max()) if len(s) else math.nan
        row["min_lobe_torque_n_m"] = float(s[:, _col("drive_torque")].min()) if len(s) else math.nan
        row["max_twist_deg"] = float(tw.max()) if tw.size else 0.0
        row["min_twist_deg"] = float(tw.min()) if tw.size else 0.0
        if len(s):
            i = int(np.argmax(s[:, _col("valve_lift")]))
            row["twist_at_peak_lift_deg"] = float(tw[i]) if tw.size else 0.0
        lobes.append(row)
    dq = b.drive_torque
    tw_all = np.abs(np.degrees(b.twist)) if b.twist.size else np.zeros((1, 1))
    jmax = int(np.unravel_index(np.argmax(tw_all), tw_all.shape)[0]) if tw_all.size else 0
    shaft = {"eigenfrequencies_hz": res.eigenfrequencies_hz[:6], "rigid": not res.eigenfrequencies_hz,
             "peak_drive_torque_n_m": float(dq.max()) if dq.size else math.nan,
             "min_drive_torque_n_m": float(dq.min()) if dq.size else math.nan,
             "mean_drive_torque_n_m": float(dq.mean()) if dq.size else math.nan,
             "max_abs_twist_deg": float(tw_all.max()) if tw_all.size else 0.0,
             "max_abs_twist_lobe": res.lobes[jmax].name}
    run = {"rpm": res.rpm, "cam_rpm": res.rpm / 2.0, "settled": res.settled, "cycles_run": res.cycles_run,
           "settle_change_rel": res.settle_change_m, "coupling_samples": coupling_samples,
           "spacing_deg": spacing_deg, "lobes": len(res.lobes)}
    return {"run": run, "shaft": shaft, "lobes": lobes}


def _col(name: str) -> int:
    from ..contract import CHANNEL_INDEX

    return CHANNEL_INDEX[name]
