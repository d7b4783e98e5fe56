"""Files of ``valvetrain-twin analyze``: summary.txt, summary.json, PNG plots, and the Rerun .rrd.

Plots (matplotlib, Agg; display units at this edge: mm, cam degrees, rpm):

* ``cycles.png`` — valve lift, velocity, acceleration and contact force against cam angle, every
  cycle overlaid and coloured by its engine speed (monitor events shaded);
* ``peaks.png`` — per-cycle peaks against engine speed (max lift, acceleration extremes, minimum
  contact force while open, max seat force), float cycles marked, the separation speed drawn;
* ``harmonics.png`` — cam-order spectrum of x'' = a/ω² (mean over cycles, and order x speed map).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .bag_analysis import Analysis, summary_text

MAX_OVERLAID = 300


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def write_json(a: Analysis, path: Path) -> Path:
    path.write_text(json.dumps(_clean(a.summary), indent=1, allow_nan=False), encoding="utf-8")
    return path


def plot_cycles(a: Analysis, path: Path) -> Path:
    plt = _mpl()
    c = a.cycles
    deg = np.degrees(c.angle)
    rows = [("valve_lift", 1e3, "valve lift [mm]"), ("valve_velocity", 1.0, "valve velocity [m/s]"),
            ("valve_acceleration", 1.0, "valve acceleration [m/s²]"), ("contact_force", 1.0, "contact force [N]")]
    n = c.index.size
    pick = np.unique(np.linspace(0, n - 1, min(n, MAX_OVERLAID)).astype(int))
    sp = c.speed_rpm
    finite = np.isfinite(sp)
    lo, hi = (float(np.nanmin(sp)), float(np.nanmax(sp))) if finite.any() else (0.0, 1.0)
    if hi <= lo:
        hi = lo + 1.0
    cmap = plt.get_cmap("viridis")
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 11), sharex=True)
    for ax, (name, scale, label) in zip(axes, rows):
        arr = c.data[name]
        for i in pick:
            col = cmap((sp[i] - lo) / (hi - lo)) if finite[i] else "0.5"
            ax.plot(deg, arr[i] * scale, color=col, lw=0.6, alpha=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for e in a.summary.get("events", [])[:200]:
        if e["kind"] in ("float", "bounce"):
            a0, a1 = e["cam_start_deg"], e["cam_end_deg"]
            for ax in axes:
                if a1 >= a0:
                    ax.axvspan(a0, a1, color="red" if e["kind"] == "float" else "orange", alpha=0.03)
    axes[-1].set_xlabel("cam angle [deg] (0 = firing TDC)")
    axes[-1].set_xlim(0, 360)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=axes, label="engine speed [rpm]", shrink=0.6)
    axes[0].set_title(f"{len(pick)} of {n} cycles overlaid, coloured by speed (float red, bounce orange)")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_peaks(a: Analysis, path: Path) -> Path:
    plt = _mpl()
    pk = [p for p in a.peaks if p["complete"]] or a.peaks
    sp = np.array([p["speed_rpm"] for p in pk], float)
    get = lambda k: np.array([np.nan if p[k] is None else p[k] for p in pk], float)  # noqa: E731
    lost = np.array([p["contact_lost_samples"] > 0 for p in pk])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    items = [(axes[0, 0], [("max_lift_mm", "max")], "valve lift [mm]"),
             (axes[0, 1], [("max_acceleration_m_s2", "max"), ("min_acceleration_m_s2", "min")], "acceleration [m/s²]"),
             (axes[1, 0], [("min_contact_force_open_n", "min while open"), ("max_contact_force_n", "max")], "contact force [N]"),
             (axes[1, 1], [("max_seat_force_n", "max")], "seat force [N]")]
    for ax, keys, label in items:
        for k, lab in keys:
            y = get(k)
            ax.plot(sp[~lost], y[~lost], ".", ms=3, label=lab)
            if lost.any():
                ax.plot(sp[lost], y[lost], "x", ms=4, color="red")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    sep = a.summary.get("separation", {})
    if sep.get("separation_speed_rpm"):
        for ax in axes.ravel():
            ax.axvline(sep["separation_speed_rpm"], color="red", ls="--", lw=1)
    for ax in axes[1]:
        ax.set_xlabel("engine speed [rpm]")
    fig.suptitle("peaks per cycle against speed (x: cycles with contact lost"
                 + (f"; separation ~{sep['separation_speed_rpm']:.0f} rpm" if sep.get("separation_speed_rpm") else "") + ")")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_harmonics(a: Analysis, path: Path) -> Path:
    plt = _mpl()
    h = a.harmonics
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    if h.get("orders"):
        amp = np.asarray(h["amplitude"]) * 1e3
        orders = np.asarray(h["orders"])
        ax1.bar(orders, amp.mean(axis=0), color="C0")
        ax1.set_xlabel("cam order [per cam revolution]")
        ax1.set_ylabel("amplitude of a/ω² [mm/rad²]")
        ax1.set_title("mean over complete cycles")
        sp = np.asarray(h["speed_rpm"])
        o = np.argsort(sp)
        im = ax2.pcolormesh(orders, sp[o], amp[o], shading="nearest", cmap="magma")
        fig.colorbar(im, ax=ax2, label="mm/rad²")
        ax2.set_xlabel("cam order")
        ax2.set_ylabel("engine speed [rpm]")
        d = a.summary.get("derived") or {}
        fn = d.get("f_n_hz")
        if fn:  # order k excites Ω when k·ω = Ω: k = f_n / (cam rev/s) = 120 f_n / rpm
            s = np.linspace(max(sp.min(), 1.0), sp.max(), 50)
            ax2.plot(120.0 * fn / s, s, "c--", lw=1, label="k ω = Ω")
            ax2.set_xlim(orders[0] - 0.5, orders[-1] + 0.5)
            ax2.legend(fontsize=8)
    else:
        ax1.text(0.5, 0.5, "no complete cycle", ha="center", transform=ax1.transAxes)
    fig.suptitle("cam-harmonic orders of the valve acceleration")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_report(a: Analysis, out: Path, plots: bool = True, rrd: bool = True, config=None,
                 rrd_full: bool = False) -> dict[str, Path]:
    """Write summary.txt, summary.json, the PNGs and analysis.rrd to ``out``; returns name -> path.
    ``rrd_full``: every sample in the .rrd (see :func:`~valvetrain_twin.record.rerun_log.log_analysis`)."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"summary.txt": out / "summary.txt", "summary.json": out / "summary.json"}
    files["summary.txt"].write_text(summary_text(a) + "\n", encoding="utf-8")
    write_json(a, files["summary.json"])
    if plots and a.cycles is not None:
        files["cycles.png"] = plot_cycles(a, out / "cycles.png")
        files["peaks.png"] = plot_peaks(a, out / "peaks.png")
        files["harmonics.png"] = plot_harmonics(a, out / "harmonics.png")
    if rrd and a.bag.samples.shape[0]:
        from ..record.rerun_log import log_analysis

        files["analysis.rrd"] = log_analysis(a, out / "analysis.rrd", config=config, full_resolution=rrd_full)
    return files
