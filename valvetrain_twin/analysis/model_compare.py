"""Model against measurement: run the twin's dynamics on a bag's own speed trace and compare.

``analyze --model CONFIG``: the :class:`~valvetrain_twin.dynamics.Stepper` of CONFIG is reset at the
bag's first sample (cam angle θ0, speed ω0, time t0) and advanced to the last sample of every
recorded block at that sample's (θ, ω, t), so that it follows the recorded speed trace block by
block (ω linear in angle between block ends, as the live sim_node does between crank messages).
Model rows and bag samples are paired by sample index k = round(θ / Δθ) at the bag's spacing Δθ.
Reported: RMS and largest |model − bag| of valve lift [mm] and acceleration [m/s²], their
correlation, and per-cycle peak differences.
"""

from __future__ import annotations

import math

import numpy as np

from ..contract import CHANNEL_INDEX
from ..errors import TwinError

CI = CHANNEL_INDEX


def run_model_on_trace(bag, spacing: float, config_path: str, overrides=None, model: str | None = None):
    """Samples (N, C) of the model driven by the bag's block-end (θ, ω, t). Returns (rows, model, valve)."""
    from ..config import load_config
    from ..dynamics import Stepper, load_valvetrain
    from ..dynamics.models import model_names

    cfg, _ = load_config(config_path, overrides)
    d = bag.derived or {}
    valve = v if isinstance(v := d.get("valve"), str) else "exhaust"
    vt = load_valvetrain(cfg, valve=valve)
    if model is None:
        model = m if isinstance(m := d.get("model"), str) and m in model_names() else "1dof"
    st = Stepper(vt, model=model, spacing_deg=math.degrees(spacing))
    s = bag.samples
    th0, w0, t0 = (float(s[0, CI[k]]) for k in ("cam_angle", "cam_speed", "time"))
    if not (math.isfinite(w0) and w0 > 0):
        raise TwinError("the bag's first sample has no positive cam speed: cannot drive the model")
    st.reset(cam_angle=th0 - 0.5 * spacing, cam_speed=w0, time=t0)
    out = []
    for a, b in bag.blocks:
        r = s[b - 1]
        w = float(r[CI["cam_speed"]])
        if not (math.isfinite(w) and w > 0):
            continue
        rows = st.advance(cam_angle=float(r[CI["cam_angle"]]), cam_speed=w, time=float(r[CI["time"]]))
        if rows.size:
            out.append(rows)
    return (np.vstack(out) if out else np.zeros((0, s.shape[1]))), model, valve


def grid_match(samples: np.ndarray, model: np.ndarray, spacing: float):
    """Rows of two sample arrays on the same cam-angle grid point (k = round(θ / spacing)):
    (common k, row indices in ``samples``, row indices in ``model``) — ``np.intersect1d``'s."""
    ks = np.rint(samples[:, CI["cam_angle"]] / spacing).astype(np.int64)
    km = np.rint(model[:, CI["cam_angle"]] / spacing).astype(np.int64)
    return np.intersect1d(ks, km, return_indices=True)


def diff_metrics(s: np.ndarray, m: np.ndarray, ib: np.ndarray, im: np.ndarray) -> tuple[dict, list[str]]:
    """model − bag of valve lift [mm], acceleration [m/s²] and contact force [N] on paired rows
    (``s[ib]``, ``m[im]``): per channel RMS, largest |difference|, the bag's range and the correlation;
    and the text parts."""
    res: dict = {}
    parts: list[str] = []
    for ch, scale, unit in (("valve_lift", 1e3, "mm"), ("valve_acceleration", 1.0, "m/s^2"),
                            ("contact_force", 1.0, "N")):
        x, y = s[ib, CI[ch]], m[im, CI[ch]]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 2:
            continue
        dlt = (y[ok] - x[ok]) * scale
        rms = float(np.sqrt(np.mean(dlt ** 2)))
        cor = float(np.corrcoef(x[ok], y[ok])[0, 1]) if np.std(x[ok]) > 0 and np.std(y[ok]) > 0 else float("nan")
        res[ch] = {"rms_diff": rms, "max_abs_diff": float(np.max(np.abs(dlt))), "unit": unit,
                   "bag_range": [float(np.min(x[ok]) * scale), float(np.max(x[ok]) * scale)], "correlation": cor}
        parts.append(f"{ch} rms {rms:.3g} {unit} (max {np.max(np.abs(dlt)):.3g}, r={cor:.3f})")
    return res, parts


def compare_with_model(bag, cyc, config_path: str, overrides=None, model: str | None = None) -> dict:
    """Differences model − bag (see module docstring) as a JSON-able dict with a ``text`` line."""
    spacing = cyc.spacing
    m, model, valve = run_model_on_trace(bag, spacing, config_path, overrides, model)
    s = bag.samples
    common, ib, im = grid_match(s, m, spacing)
    res = {"model": model, "valve": valve, "config": str(config_path), "compared_samples": int(common.size)}
    if common.size == 0:
        res["text"] = "no sample of the model coincides with the bag's"
        return res
    metrics, parts = diff_metrics(s, m, ib, im)
    res.update(metrics)
    # per-cycle peaks
    cyc_b = np.floor(s[ib, CI["cam_angle"]] / (2 * math.pi)).astype(int)
    peaks = []
    for c in np.unique(cyc_b):
        sel = cyc_b == c
        lb, lm = s[ib[sel], CI["valve_lift"]], m[im[sel], CI["valve_lift"]]
        if np.isfinite(lb).any() and np.isfinite(lm).any():
            peaks.append({"cycle": int(c), "bag_max_lift_mm": float(np.nanmax(lb) * 1e3),
                          "model_max_lift_mm": float(np.nanmax(lm) * 1e3)})
    res["peaks_per_cycle"] = peaks
    res["text"] = f"{model} model of {valve}: " + "; ".join(parts)
    return res
