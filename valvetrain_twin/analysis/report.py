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
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..monitor.events import EVENT_TYPES
from .bag_analysis import Analysis
from .recording import summary_text

#: shading colour of an event kind in cycles.png (a kind without one: SHADE_OTHER)
SHADE_COLORS = {"float": "red", "bounce": "orange"}
SHADE_OTHER = "purple"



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


#: cycles drawn one by one in cycles.png (the rest is the 5-95 % band)
N_DRAWN = 5


def _spans(ranges_deg, width: float = 1.0) -> list[tuple[float, float]]:
    """Union of cam-angle ranges [deg] (mod 360) as sorted (start, end) spans on a ``width`` grid."""
    cover = np.zeros(int(360 / width) + 1, bool)
    for a0, a1 in ranges_deg:
        a0, a1 = a0 % 360.0, a1 % 360.0
        if a1 < a0:
            cover[int(a0 / width):] = True
            a0 = 0.0
        cover[int(a0 / width):int(math.ceil(a1 / width)) + 1] = True
    out, i = [], 0
    while i < cover.size:
        if cover[i]:
            j = i
            while j + 1 < cover.size and cover[j + 1]:
                j += 1
            out.append((i * width, min(360.0, (j + 1) * width)))
            i = j + 1
        else:
            i += 1
    return out


def cycles_figure(a: Analysis):
    """cycles.png: per channel the 5-95 % band and the median over all cycles, ``N_DRAWN`` cycles spread
    over the speed range drawn and labelled by speed, the kinematic lift as a labelled reference, the
    cam ranges with float / bounce events shaded once (the union of their ranges)."""
    plt = _mpl()
    c = a.cycles
    assert c is not None, "cycles_figure: the analysis has no cycles (callers check a.cycles)"
    deg = np.degrees(c.angle)
    rows = [("valve_lift", 1e3, "valve lift [mm]"), ("valve_velocity", 1.0, "valve velocity [m/s]"),
            ("valve_acceleration", 1.0, "valve acceleration [m/s²]"), ("contact_force", 1.0, "contact force [N]")]
    n = c.index.size
    sp = c.speed_rpm
    ok = np.isfinite(sp) & c.complete if c.complete.any() else np.isfinite(sp)
    cand = np.flatnonzero(ok) if ok.any() else np.arange(n)
    order = cand[np.argsort(sp[cand])] if ok.any() else cand
    pick = order[np.unique(np.linspace(0, order.size - 1, min(order.size, N_DRAWN)).astype(int))]
    cmap = plt.get_cmap("viridis")
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 11), sharex=True)
    evs = a.summary.get("events", [])
    # the cam ranges of the events that stand for an ERROR (their type's severity: float, bounce, ...)
    spans = {k: _spans([(e["cam_start_deg"], e["cam_end_deg"]) for e in evs if e["kind"] == k])
             for k, cls in EVENT_TYPES.items() if cls.severity == "ERROR"}
    for ax, (name, scale, label) in zip(axes, rows):
        arr = c.data[name] * scale
        with warnings.catch_warnings():  # all-NaN bins of a short recording
            warnings.simplefilter("ignore", RuntimeWarning)
            lo, med, hi = np.nanpercentile(arr, [5, 50, 95], axis=0)
        ax.fill_between(deg, lo, hi, color="0.75", alpha=0.6, lw=0, label=f"5-95 % of {n} cycles")
        ax.plot(deg, med, color="k", lw=1.0, label="median cycle")
        for j, i in enumerate(pick):
            col = cmap(j / max(1, len(pick) - 1))
            ax.plot(deg, arr[i], color=col, lw=0.9,
                    label=f"cycle at {sp[i]:.0f} rpm" if np.isfinite(sp[i]) else f"cycle {c.index[i]}")
        if name == "valve_lift" and "kinematic_lift" in c.data:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                kin = np.nanmedian(c.data["kinematic_lift"], axis=0) * scale
            ax.plot(deg, kin, color="C3", lw=1.2, ls="--", label="kinematic lift (cam law)")
        if name == "contact_force":
            ax.axhline(0.0, color="0.3", lw=0.6, gid="reference")
        for kind, kind_spans in spans.items():
            for k, (s0, s1) in enumerate(kind_spans):
                ax.axvspan(s0, s1, color=SHADE_COLORS.get(kind, SHADE_OTHER), alpha=0.12, lw=0,
                           label=f"{kind} events (cam range)" if k == 0 else "_nolegend_")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="center right", ncol=2)  # the same lines in every panel: one legend
    axes[-1].set_xlabel("cam angle [deg] (0 = firing TDC)")
    with warnings.catch_warnings():  # the x range: the valve event (lift above 1 % of its peak) ± 25°
        warnings.simplefilter("ignore", RuntimeWarning)
        top = np.nanmax(c.data["valve_lift"], axis=0)
    open_: Any = np.flatnonzero(np.isfinite(top) & (top > 0.01 * np.nanmax(top))) if np.isfinite(top).any() else []
    if len(open_) and open_[-1] - open_[0] < 0.8 * deg.size:
        axes[-1].set_xlim(max(0.0, deg[open_[0]] - 25.0), min(360.0, deg[open_[-1]] + 25.0))
    else:
        axes[-1].set_xlim(0, 360)
    axes[0].set_title(f"{n} cycles: band and median, {len(pick)} cycles across the speed range "
                      f"({np.nanmin(sp):.0f}-{np.nanmax(sp):.0f} rpm)" if np.isfinite(sp).any() else f"{n} cycles")
    fig.tight_layout()
    return fig


def _save(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (PNG, 90 dpi) and close it."""
    fig.savefig(path, dpi=90)
    _mpl().close(fig)
    return path


def plot_cycles(a: Analysis, path: Path) -> Path:
    return _save(cycles_figure(a), path)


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
    return _save(fig, path)


def harmonics_figure(a: Analysis):
    """harmonics.png: mean cam-order spectrum (the orders that meet the spring surge within the run's
    speed range shaded) and the order x speed map with the lines k·ω = Ω (natural frequency, eq 2) and
    k·ω = 2π f_surge (spring surge: the resonance events are about this line)."""
    plt = _mpl()
    h = a.harmonics
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.8))
    d = a.summary.get("derived") or {}
    if h.get("orders"):
        amp = np.asarray(h["amplitude"]) * 1e3
        orders = np.asarray(h["orders"])
        sp = np.asarray(h["speed_rpm"])
        ax1.bar(orders, amp.mean(axis=0), color="C0", label="mean amplitude over complete cycles")
        ax1.set_xlabel("cam order k [per cam revolution]")
        ax1.set_ylabel("amplitude of a/ω² [mm/rad²]")
        fs = d.get("surge_hz")
        if fs and sp.size:  # order k meets the surge when k · (rpm/120) = f_surge
            k_lo, k_hi = 120.0 * fs / max(sp.max(), 1.0), 120.0 * fs / max(sp.min(), 1.0)
            ax1.axvspan(k_lo, min(k_hi, orders[-1] + 0.5), color="m", alpha=0.12,
                        label=f"orders at the spring surge {fs:.0f} Hz in {sp.min():.0f}-{sp.max():.0f} rpm")
        ax1.set_xlim(orders[0] - 0.5, orders[-1] + 0.5)
        ax1.legend(fontsize=8, loc="upper right")
        ax1.grid(alpha=0.3)
        o = np.argsort(sp)
        im = ax2.pcolormesh(orders, sp[o], amp[o], shading="nearest", cmap="magma")
        fig.colorbar(im, ax=ax2, label="amplitude of a/ω² [mm/rad²]")
        ax2.set_xlabel("cam order k [per cam revolution]")
        ax2.set_ylabel("engine speed [rpm]")
        s = np.linspace(max(sp.min(), 1.0), sp.max(), 50)
        fn = d.get("f_n_hz")
        if fn:
            ax2.plot(120.0 * fn / s, s, "c--", lw=1.2, label=f"k ω = Ω (f_n {fn:.0f} Hz, eq 2)")
        if fs:
            ax2.plot(120.0 * fs / s, s, color="lime", ls="-", lw=1.6, label=f"k ω = 2π f_surge ({fs:.0f} Hz)")
        ax2.set_xlim(orders[0] - 0.5, orders[-1] + 0.5)
        ax2.set_ylim(sp.min(), sp.max())
        if fn or fs:
            ax2.legend(fontsize=8, loc="upper right")
    else:
        ax1.text(0.5, 0.5, "no complete cycle", ha="center", transform=ax1.transAxes)
    fig.suptitle("cam-harmonic orders of the valve acceleration")
    fig.tight_layout()
    return fig


def plot_harmonics(a: Analysis, path: Path) -> Path:
    return _save(harmonics_figure(a), path)


def camshaft_figure(a: Analysis):
    """camshaft.png of a camshaft bag: per lobe the median cycle of the valve lift and of the contact force
    against its own cam angle (0 = its cylinder's firing TDC), lobes with a float event dashed; the shaft
    twist at every lobe and the drive torque on the shaft over the last drive revolution."""
    from .bag_analysis import CAM_CI

    plt = _mpl()
    fig, axes = plt.subplots(4, 1, figsize=(10, 12))
    floats = set((a.summary.get("lobes_with_events") or {}).get("float") or [])
    cs = a.bag.camshaft
    for j, (name, sub) in enumerate(a.lobes.items()):
        c = sub.cycles
        if c is None:
            continue
        deg = np.degrees(c.angle)
        ls = "--" if name in floats else "-"
        lab = name + (" (float)" if name in floats else "")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            axes[0].plot(deg, np.nanmedian(c.data["valve_lift"], axis=0) * 1e3, ls=ls, lw=1.0, label=lab, color=f"C{j % 10}")
            axes[1].plot(deg, np.nanmedian(c.data["contact_force"], axis=0), ls=ls, lw=1.0, label=lab,
                         color=f"C{j % 10}")
    axes[0].set_ylabel("valve lift [mm]\n(median cycle)")
    axes[1].set_ylabel("contact force [N]\n(median cycle)")
    axes[1].axhline(0.0, color="0.3", lw=0.6, gid="reference")
    for ax in axes[:2]:
        ax.set_xlabel("cam angle of the lobe's cylinder [deg] (0 = its firing TDC)")
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    if cs is not None and cs.samples.shape[1] > 1:
        names = cs.lobes
        infos = {d.get("lobe"): d for d in ((a.bag.derived or {}).get("lobes") or []) if isinstance(d, dict)}
        off0 = math.radians(float((infos.get(names[0]) or {}).get("offset_cam_deg") or 0.0))
        th = cs.samples[0, :, CAM_CI["cam_angle"]] + off0
        sel = np.flatnonzero(th > th[-1] - 2 * math.pi + 1e-9)
        x = np.degrees(np.mod(th[sel], 2 * math.pi))
        o = np.argsort(x, kind="stable")
        sel, x = sel[o], x[o]
        for j, name in enumerate(names):
            axes[2].plot(x, np.degrees(cs.samples[j, sel, CAM_CI["shaft_twist"]]), lw=1.0, color=f"C{j % 10}", label=name)
        axes[3].plot(x, cs.samples[0, sel, CAM_CI["shaft_drive_torque"]], color="k", lw=1.2, label="drive torque on the shaft")
        dt = a.summary.get("drive_torque") or {}
        if "last_rev_mean_n_m" in dt:
            axes[3].axhline(dt["last_rev_mean_n_m"], color="C3", ls="--", lw=1.0,
                            label=f"its mean over the revolution {dt['last_rev_mean_n_m']:.2f} N·m")
        axes[2].legend(fontsize=7, ncol=3, loc="upper right")
        axes[3].legend(fontsize=8, loc="upper right")
    axes[2].set_ylabel("shaft twist at the lobe [deg]")
    axes[2].set_xlabel("drive angle, the last revolution [cam deg] (0 = cylinder 1's firing TDC)")
    axes[3].set_ylabel("drive torque [N·m]")
    axes[3].set_xlabel("drive angle, the last revolution [cam deg] (0 = cylinder 1's firing TDC)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"camshaft, {len(a.lobes)} lobes")
    fig.tight_layout()
    return fig


def plot_camshaft(a: Analysis, path: Path) -> Path:
    return _save(camshaft_figure(a), path)


def write_report(a: Analysis, out: Path, plots: bool = True, rrd: bool = True, config=None,
                 rrd_full: bool = False) -> dict[str, Path]:
    """Write summary.txt, summary.json, the PNGs and analysis.rrd to ``out``; returns name -> path.
    ``rrd_full``: every sample in the .rrd (see :func:`~valvetrain_twin.record.rerun_log.log_analysis`)."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"summary.txt": out / "summary.txt", "summary.json": out / "summary.json"}
    files["summary.txt"].write_text(summary_text(a) + "\n", encoding="utf-8")
    write_json(a, files["summary.json"])
    if plots and a.cycles is not None and a.summary.get("mode") != "camshaft":
        files["cycles.png"] = plot_cycles(a, out / "cycles.png")
        files["peaks.png"] = plot_peaks(a, out / "peaks.png")
        files["harmonics.png"] = plot_harmonics(a, out / "harmonics.png")
    if a.summary.get("mode") == "camshaft":
        if plots and a.lobes:
            files["camshaft.png"] = plot_camshaft(a, out / "camshaft.png")
        if rrd and a.bag.camshaft is not None and a.bag.camshaft.samples.shape[1] > 1:
            from ..record.rerun_camshaft import log_camshaft_analysis

            files["analysis.rrd"] = log_camshaft_analysis(a, out / "analysis.rrd", full_resolution=rrd_full)
        return files
    if rrd and a.bag.samples.shape[0]:
        from ..record.rerun_log import log_analysis

        files["analysis.rrd"] = log_analysis(a, out / "analysis.rrd", config=config, full_resolution=rrd_full)
    return files
