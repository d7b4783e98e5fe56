"""``compare``: the model on a bench bag's own speed trace beside the measured channels, per cycle.

The model run is :func:`valvetrain_twin.analysis.model_compare.run_model_on_trace` (the one of
``analyze --model``): the Stepper of the config is reset at the bag's first sample and advanced to
the end of every sample block at that block's last (θ, ω, t). Model rows and measured samples are
paired by grid index k = round(θ / Δθ). The first ``skip_cycles`` cam cycles (default 1) are left
out of every figure: the model starts there from its quasi-static state, not from the bench's
running state.

Per measured channel (lift, velocity, acceleration, forces): RMS and largest |model − measured|
over all paired samples and per cycle, and the correlation. **Phase**: per cycle (cycles with at least 90 % of their samples), the cam-angle
shift of the measured lift against the model's that minimises their squared difference (searched
over ±``max_phase_deg`` on the grid, refined by a parabola through the three best shifts);
positive = the measurement comes later. **Float**: the model floats in a cycle when its cam contact
opens (``contact_lost``) during the valve-open event (:func:`valvetrain_twin.dynamics.batch.open_events`);
the measurement floats when its lift exceeds the model's kinematic lift by more than ``float_tol_mm``
(default 0.02 mm) on at least ``float_min_samples`` (3) consecutive samples while the cam lifts the
valve (a train in contact stays below the cam: lift = cam − compression; the run length keeps a
noise spike from counting).
Float onset = the lowest cycle speed with float, for both.
"""

from __future__ import annotations

import math

import numpy as np

from ..contract import CHANNEL_INDEX
from ..errors import BagError, TwinError

CI = CHANNEL_INDEX
TWO_PI = 2.0 * math.pi
#: channels compared when measured: (name, factor SI -> shown unit, unit)
COMPARED = (("valve_lift", 1e3, "mm"), ("valve_velocity", 1.0, "m/s"), ("valve_acceleration", 1.0, "m/s^2"),
            ("contact_force", 1.0, "N"), ("seat_force", 1.0, "N"), ("spring_force_retainer", 1.0, "N"),
            ("spring_force_seat", 1.0, "N"))


def paired(bag, config: str, overrides=None, model: str | None = None, skip_cycles: int = 1):
    """(measured rows, model rows, spacing, model name, valve) paired by grid index, the first
    ``skip_cycles`` cycles of the model run left out."""
    from ..analysis.bag_analysis import per_cycle
    from ..analysis.model_compare import grid_match, run_model_on_trace

    if bag.samples.shape[0] < 2:
        raise BagError(f"bag {str(bag.path)!r} has no sample blocks to compare")
    cyc = per_cycle(bag.samples)
    sp = cyc.spacing
    m, model, valve = run_model_on_trace(bag, sp, config, overrides, model)
    s = bag.samples
    _, ib, im = grid_match(s, m, sp)
    if ib.size:
        th0 = s[ib[0], CI["cam_angle"]]
        keep = s[ib, CI["cam_angle"]] >= th0 + skip_cycles * TWO_PI - 1e-9
        ib, im = ib[keep], im[keep]
    if ib.size < 2:
        raise TwinError(f"bag {str(bag.path)!r}: fewer than 2 samples to compare after the first {skip_cycles} "
                        "cycle(s)", "give a longer file or --skip-cycles 0")
    return s[ib], m[im], sp, model, valve


def _phase(x: np.ndarray, y: np.ndarray, max_shift: int) -> float:
    """Shift (in samples) of x against y minimising mean (x[i] − y[i − s])², parabola-refined; NaN if undefined."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 4 * max_shift or np.std(y[ok]) == 0:
        return math.nan
    n = x.size
    costs = []
    for s in range(-max_shift, max_shift + 1):
        a = x[max(0, s):n + min(0, s)]
        b = y[max(0, -s):n - max(0, s)]
        g = np.isfinite(a) & np.isfinite(b)
        costs.append(np.mean((a[g] - b[g]) ** 2) if g.sum() > 2 else np.inf)
    c = np.array(costs)
    j = int(np.argmin(c))
    if 0 < j < c.size - 1 and np.all(np.isfinite(c[j - 1:j + 2])):
        den = c[j - 1] - 2 * c[j] + c[j + 1]
        off = 0.5 * (c[j - 1] - c[j + 1]) / den if den > 0 else 0.0
    else:
        off = 0.0
    return float(j - max_shift + off)


def compare_bench(bag_or_path, config: str, overrides=None, model: str | None = None, skip_cycles: int = 1,
                  float_tol_mm: float = 0.02, max_phase_deg: float = 5.0, float_min_samples: int = 3) -> dict:
    """Model against the bag's measurement (module docstring); a JSON-able dict with ``lines`` (text)."""
    from ..analysis.bag_analysis import load_bag
    from ..dynamics.batch import _runs, open_events
    from ..units import cam_rad_s_to_engine_rpm

    bag = load_bag(bag_or_path) if not hasattr(bag_or_path, "samples") else bag_or_path
    s, m, sp, model, valve = paired(bag, config, overrides, model, skip_cycles)
    th = s[:, CI["cam_angle"]]
    cyc = np.floor(th / TWO_PI + 1e-9).astype(np.int64)
    out = {"bag": str(bag.path), "config": str(config), "model": model, "valve": valve,
           "spacing_deg": math.degrees(sp), "skip_cycles": skip_cycles, "compared_samples": int(th.size),
           "cycles": int(np.unique(cyc).size), "channels": {}}
    lines = [f"{model} model of the {valve} valve ({config}) on the bag's speed trace: {th.size:,} samples, "
             f"{out['cycles']} cycles compared (first {skip_cycles} skipped)"]
    for ch, k, unit in COMPARED:
        x, y = s[:, CI[ch]], m[:, CI[ch]]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 2:
            continue
        d = (y - x) * k
        per = []
        for c in np.unique(cyc):
            g = ok & (cyc == c)
            if g.sum() >= 2:
                per.append({"cycle": int(c), "speed_rpm": float(cam_rad_s_to_engine_rpm(np.nanmean(s[g, CI["cam_speed"]]))),
                            "rms": float(np.sqrt(np.mean(d[g] ** 2))), "max_abs": float(np.max(np.abs(d[g])))})
        cor = float(np.corrcoef(x[ok], y[ok])[0, 1]) if np.std(x[ok]) > 0 and np.std(y[ok]) > 0 else math.nan
        rng = float(np.ptp(x[ok]) * k)
        r = {"unit": unit, "rms": float(np.sqrt(np.mean(d[ok] ** 2))), "max_abs": float(np.max(np.abs(d[ok]))),
             "mean": float(np.mean(d[ok])), "correlation": cor, "measured_range": rng, "per_cycle": per}
        out["channels"][ch] = r
        lines.append(f"  {ch:22s} rms {r['rms']:.4g} {unit}, max {r['max_abs']:.4g} {unit} "
                     f"({100 * r['rms'] / rng if rng > 0 else math.nan:.2g} % of its range), r = {cor:.4f}")
    if not out["channels"]:
        raise TwinError(f"bag {str(bag.path)!r}: no measured channel the model has (lift, velocity, acceleration, "
                        "forces)", "import the lift or acceleration channel")
    # phase of the lift per cycle
    if "valve_lift" in out["channels"]:
        ms = max(1, int(round(math.radians(max_phase_deg) / sp)))
        ph = []
        full = 0.9 * TWO_PI / sp          # whole cycles only: a part-cycle of base circle has no phase
        for c in np.unique(cyc):
            g = cyc == c
            if g.sum() >= full and g.sum() > 4 * ms:
                p = _phase(s[g, CI["valve_lift"]], m[g, CI["valve_lift"]], ms)
                if math.isfinite(p):
                    ph.append({"cycle": int(c), "phase_cam_deg": p * math.degrees(sp)})
        vals = np.array([p["phase_cam_deg"] for p in ph])
        out["phase"] = {"per_cycle": ph, "mean_cam_deg": float(vals.mean()) if vals.size else None,
                        "std_cam_deg": float(vals.std()) if vals.size else None,
                        "search_cam_deg": max_phase_deg}
        if vals.size:
            lines.append(f"  phase of the measured lift: {vals.mean():+.3f} cam deg (std {vals.std():.3f} over "
                         f"{vals.size} cycles; + = measurement later)")
    # float onset, measured vs predicted
    kin, lost = m[:, CI["kinematic_lift"]], m[:, CI["contact_lost"]] > 0.5
    _, span, _ = open_events(kin, m[:, CI["seated"]] > 0.5, m[:, CI["valve_lift"]])
    fl = []
    lift_x = s[:, CI["valve_lift"]]
    have_lift = np.isfinite(lift_x).any()
    for c in np.unique(cyc):
        g = cyc == c
        rpm = float(cam_rad_s_to_engine_rpm(np.nanmean(s[g, CI["cam_speed"]])))
        pred = bool((lost & span & g & (kin > 0)).any())
        meas = None
        if have_lift:
            over = ((lift_x - kin) * 1e3 > float_tol_mm) & g & (kin > 0)
            meas = any(b - a + 1 >= float_min_samples for a, b in _runs(over))
        fl.append({"cycle": int(c), "speed_rpm": rpm, "predicted": pred, "measured": meas})

    def onset(key):
        sp_ = [f["speed_rpm"] for f in fl if f[key]]
        return min(sp_) if sp_ else None

    out["float"] = {"tolerance_mm": float_tol_mm, "per_cycle": fl, "predicted_onset_rpm": onset("predicted"),
                    "measured_onset_rpm": onset("measured") if have_lift else None,
                    "speed_range_rpm": [min(f["speed_rpm"] for f in fl), max(f["speed_rpm"] for f in fl)]}
    f_ = out["float"]
    txt = lambda v: f"{v:.0f} rpm" if v is not None else "none"  # noqa: E731
    lines.append(f"  float onset: measured {txt(f_['measured_onset_rpm']) if have_lift else 'n/a (no lift)'}, "
                 f"predicted {txt(f_['predicted_onset_rpm'])} (over {f_['speed_range_rpm'][0]:.0f}-"
                 f"{f_['speed_range_rpm'][1]:.0f} rpm; measured = lift above the model's cam by > {float_tol_mm:g} mm "
                 f"on >= {float_min_samples} samples)")
    out["lines"] = lines
    out["_rows"] = (s, m)
    return out


def compare_figure(res: dict):
    """Figure: measured vs model lift, acceleration and spring force over the last complete compared
    cycle (≥ 90 % of its samples; else the fullest one), model − measured beside each on its right
    axis, and the RMS error per cycle against the cycle's speed; phase and float onset in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..units import cam_rad_s_to_engine_rpm

    s, m = res["_rows"]
    th = s[:, CI["cam_angle"]]
    cyc = np.floor(th / TWO_PI + 1e-9).astype(np.int64)
    ids, counts = np.unique(cyc, return_counts=True)
    full = ids[counts >= 0.9 * TWO_PI / math.radians(res["spacing_deg"])]
    pick = int(full.max()) if full.size else int(ids[np.argmax(counts)])
    last = cyc == pick
    chans = [c for c in ("valve_lift", "valve_acceleration", "spring_force_seat") if c in res["channels"]]
    fig, axes = plt.subplots(len(chans) + 1, 1, figsize=(9, 2.6 * (len(chans) + 1)), squeeze=False)
    ang = np.degrees(np.mod(th[last], TWO_PI))
    factor = dict((n, f) for n, f, _ in COMPARED)
    for ax, ch in zip(axes[:, 0], chans):
        k = factor[ch]
        unit = res["channels"][ch]["unit"]
        ax.plot(ang, s[last, CI[ch]] * k, ".", ms=2, label="measured")
        ax.plot(ang, m[last, CI[ch]] * k, "-", lw=1, label=f"model ({res['model']})")
        ax.set_ylabel(f"{ch} [{unit}]")
        # the difference: invisible at the scale of the signal (µm on a 15 mm lift), so on its own axis
        dk, du = (1e3, "µm") if ch == "valve_lift" else (1.0, unit)
        ax2 = ax.twinx()
        ax2.plot(ang, (m[last, CI[ch]] - s[last, CI[ch]]) * k * dk, "-", color="0.5", lw=0.6,
                 label="model − measured (right axis)")
        ax2.set_ylabel(f"model − meas. [{du}]", color="0.4")
        ax.set_zorder(ax2.get_zorder() + 1)      # the signals over the difference
        ax.patch.set_visible(False)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=7)
    ph = res.get("phase", {}).get("mean_cam_deg")
    fl = res.get("float", {})
    rpm = lambda v: f"{v:.0f} rpm" if v is not None else "none"  # noqa: E731
    axes[0, 0].set_title(f"{res['valve']} valve, cycle {pick} ({cam_rad_s_to_engine_rpm(np.nanmean(s[last, CI['cam_speed']])):.0f}"
                         f" rpm): measured vs model\nphase {'n/a' if ph is None else f'{ph:+.3f} cam deg'}; float "
                         f"onset measured {rpm(fl.get('measured_onset_rpm'))}, predicted "
                         f"{rpm(fl.get('predicted_onset_rpm'))}", fontsize=10)
    axes[-2, 0].set_xlabel("cam angle [deg] (0 = firing TDC)")
    ax = axes[-1, 0]
    for ch in chans:
        pc = res["channels"][ch]["per_cycle"]
        rng = res["channels"][ch]["measured_range"] or 1.0
        ax.plot([p["speed_rpm"] for p in pc], [100 * p["rms"] / rng for p in pc], "o-", ms=3, label=ch)
    ax.set_xlabel("engine speed of the cycle [rpm] (one point per cam cycle)")
    ax.set_ylabel("RMS error [% of range]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
