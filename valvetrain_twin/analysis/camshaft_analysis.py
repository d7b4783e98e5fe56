"""Offline analysis of a bag of sim_node's camshaft mode (``camshaft/samples``, every lobe in one stream).

:func:`analyze_camshaft` runs the single valve's pipeline (:func:`~.bag_analysis.analyze_data`: per-cycle
folding, the live monitor's :class:`~valvetrain_twin.monitor.StreamMonitor` with its float, bounce and
resonance detectors, peaks per cycle, separation speed, cam-harmonic orders, live against offline events)
on **each lobe's** slice of the stream, with the lobe's own derived quantities (Ω, surge, cam spectrum of
its valvetrain, from ``valvetrain/derived``'s ``lobes``) — what ``monitor_node camshaft_mode:=true`` does
live. Per lobe channel conventions are the contract's (docs/interfaces.md): ``cam_angle`` is the lobe's
own untwisted cam angle (0 = its cylinder's firing TDC), ``drive_torque`` its load torque T_j on the
shaft [N·m]; ``shaft_twist`` φ_j [rad] and ``shaft_drive_torque`` (the torque the drive delivers to the
whole shaft, the same in every lobe's rows) [N·m] are summarised once for the shaft.

The completeness of the recording is checked once, on the drive's angle (lobe 0's cam angle + its
phase), against the publishers' counts. ``--model``: the whole camshaft re-simulated on the drive trace
by the caller's runner and compared per lobe (:func:`compare_camshaft_with_model`). ROS-free (numpy).
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np

from ..contract import CHANNEL_NAMES, N_CHANNELS
from ..errors import InputError
from ..units import cam_rad_s_to_engine_rpm
from .bag_analysis import (CAM_CI, TWO_PI, Analysis, BagData, analyze_data, completeness, live_verdicts,
                           monitor_setup, summary_head_lines)

#: the one line ``analyze --model`` gives for a camshaft bag
MODEL_NOTE = ("--model: no camshaft re-simulation was given (model_runner), so this camshaft bag is analysed "
              "without the model; `valvetrain-twin analyze BAG --model CAMSHAFT.yaml` runs it")
#: keys of a lobe's analysis summary that belong to the whole bag (kept once, at the top)
_BAG_KEYS = ("bag", "recovered", "warnings", "topics", "completeness", "live_diagnostics", "channels_present")
_NAME = re.compile(r"^c(\d+)_(.+)$")


def lobe_identity(name: str, info: dict | None) -> dict:
    """Cylinder and valvetrain of lobe ``name``: from its ``valvetrain/derived`` entry, else from a name of
    the shipped form ``c<cylinder>_<valvetrain>`` (``c5_exhaust``), else unknown (None)."""
    info = info or {}
    m = _NAME.match(name)
    cyl = info.get("cylinder", int(m.group(1)) if m else None)
    vt = info.get("valvetrain") or info.get("valve") or (m.group(2) if m else None)
    return {"lobe": name, "cylinder": None if cyl is None else int(cyl), "valvetrain": vt,
            "model": info.get("model"), "position_mm": info.get("position_mm"),
            "offset_cam_deg": info.get("offset_cam_deg")}


def lobe_label(ident: dict) -> str:
    """``c5_exhaust (cylinder 5, exhaust)``."""
    raw = [f"cylinder {ident['cylinder']}" if ident.get("cylinder") is not None else None, ident.get("valvetrain")]
    parts = [str(p) for p in raw if p]
    return ident["lobe"] + (f" ({', '.join(parts)})" if parts else "")


def _lobe_infos(derived: dict, names: list[str]) -> dict[str, dict]:
    lobes = derived.get("lobes") if isinstance(derived, dict) else None
    by = {d["lobe"]: d for d in (lobes if isinstance(lobes, list) else [])
          if isinstance(d, dict) and isinstance(d.get("lobe"), str)}
    return {n: by.get(n, {}) for n in names}


def _drive_torque_summary(cs, lobe_samples: np.ndarray, th_drive: np.ndarray) -> dict:
    """Peak, minimum, mean and RMS of the shaft's drive torque [N·m], its mean power [kW] (T·ω), and the
    mean over the last whole drive revolution beside the sum of the lobes' mean load torques over it
    (equal in a periodic steady state: the shaft's inertia and damping torques average out over a period;
    while the speed changes they differ by the shaft's J·θ̈_d)."""
    T = cs.samples[0, :, CAM_CI["shaft_drive_torque"]]
    w = cs.samples[0, :, CAM_CI["cam_speed"]]
    ok = np.isfinite(T)
    if not ok.any():
        return {"available": False}
    out: dict[str, Any] = {"available": True, "peak_n_m": float(np.nanmax(T)), "min_n_m": float(np.nanmin(T)),
                           "mean_n_m": float(np.nanmean(T)), "rms_n_m": float(np.sqrt(np.nanmean(T[ok] ** 2))),
                           "peak_abs_n_m": float(np.nanmax(np.abs(T)))}
    with np.errstate(invalid="ignore"):
        out["mean_power_kw"] = float(np.nanmean(T * w)) * 1e-3
    if th_drive.size > 1 and th_drive[-1] - th_drive[0] >= TWO_PI:
        sel = th_drive > th_drive[-1] - TWO_PI + 1e-9        # the last revolution: one sample a bin
        load = lobe_samples[:, sel, CAM_CI["drive_torque"]]
        out["last_rev_mean_n_m"] = float(np.nanmean(T[sel]))
        out["last_rev_sum_lobe_mean_load_n_m"] = float(np.nansum(np.nanmean(load, axis=1)))
        with np.errstate(invalid="ignore"):
            out["last_rev_speed_rpm"] = float(cam_rad_s_to_engine_rpm(np.nanmean(w[sel])))
    return out


def _camshaft_of(bag: BagData):
    """The bag's ``camshaft/samples`` (a bag of sim_node's camshaft mode; raises for any other)."""
    cs = bag.camshaft
    if cs is None:
        raise InputError(f"bag {bag.path}: no camshaft/samples (not a recording of sim_node's camshaft mode)",
                         "analyse it as a single-valve bag (analysis.recording.analyze_bag chooses)")
    return cs


def drive_samples(bag: BagData) -> np.ndarray:
    """Lobe 0's 14 contract channels of ``bag.camshaft`` on the drive's angle (its cam angle + its phase,
    from ``valvetrain/derived``): the one stream whose completeness is checked (sim_node's restart events
    carry the drive angle). A copy (n × 14)."""
    cs = _camshaft_of(bag)
    off0 = math.radians(float(_lobe_infos(bag.derived, cs.lobes)[cs.lobes[0]].get("offset_cam_deg") or 0.0))
    drive = np.ascontiguousarray(cs.samples[0, :, :N_CHANNELS])
    drive[:, CAM_CI["cam_angle"]] += off0
    return drive


def camshaft_completeness(bag: BagData, spacing_rad: float | None = None, published: dict | None = None,
                          drive: np.ndarray | None = None) -> dict:
    """:func:`~.bag_analysis.completeness` of a camshaft bag: the stream once, on the drive's angle
    (:func:`drive_samples`); ``published``: the publishers' counts where known better than the bag's
    diagnostics (e.g. what the demo heard live)."""
    d = drive_samples(bag) if drive is None else drive
    return completeness(dataclasses.replace(bag, samples=d, blocks=list(_camshaft_of(bag).blocks), camshaft=None),
                        spacing_rad, published=published)


def compare_lobe_events(live: list[dict], a: Analysis, tol_rad: float | None = None) -> dict[str, dict]:
    """Per lobe of a camshaft analysis ``a``: the ``live`` events (tagged ``lobe``, e.g. what the demo heard
    on ``valvetrain/events``) against those the offline monitor found on that lobe's slice
    (:func:`~.bag_analysis.compare_events`; ``tol_rad`` default: one sample spacing). Events of no lobe
    (sim_node's restarts) are left out. Returns {lobe: the comparison}."""
    from .bag_analysis import compare_events

    out: dict[str, dict] = {}
    for name, sub in (getattr(a, "lobes", None) or {}).items():
        tol = tol_rad if tol_rad is not None else (sub.cycles.spacing * 1.000001 if sub.cycles is not None
                                                    else math.radians(0.5))
        mine = [e for e in live if isinstance(e, dict) and e.get("lobe") == name]
        out[name] = compare_events(mine, sub.summary.get("events") or [], tol_rad=tol)
    return out


def compare_camshaft_with_model(bag: BagData, runner, config_path: str, overrides=None,
                                model: str | None = None) -> dict:
    """``analyze --model CAMSHAFT.yaml`` of a camshaft bag: ``runner(drive, blocks, config_path, overrides,
    model)`` re-simulates the whole camshaft on the bag's drive trace
    (:func:`valvetrain_twin.live_camshaft.run_camshaft_on_trace`, given by the caller: this layer does not
    build camshafts) and returns ((L, M, 17) rows, lobe names); each lobe of the bag is compared with the
    model's lobe of the same name, row by row on its own cam-angle grid (:func:`.model_compare.grid_match`,
    :func:`.model_compare.diff_metrics`). A JSON-able dict: per lobe the differences, and a ``text`` line."""
    from ..errors import TwinError
    from .model_compare import diff_metrics, grid_match

    cs = _camshaft_of(bag)
    drive = drive_samples(bag)
    try:
        rows, names = runner(drive, list(cs.blocks), config_path, overrides or (), model)
    except TwinError as exc:     # e.g. a single-valve config for a camshaft bag: the rest of the analysis stands
        return {"skipped": True, "text": f"--model {config_path}: {' '.join(str(exc).split())}; the camshaft "
                                         "bag is analysed without the model"}
    th = drive[:, CAM_CI["cam_angle"]]
    spacing = float(np.median(np.diff(th))) if th.size > 1 else math.radians(1.0)
    res: dict[str, Any] = {"config": str(config_path), "model": model or "per lobe (the file's)", "lobes": {}}
    worst = (None, -1.0)
    for j, name in enumerate(cs.lobes):
        if name not in names:
            res["lobes"][name] = {"text": "no lobe of this name in the model's camshaft"}
            continue
        s = cs.samples[j, :, :N_CHANNELS]
        m = rows[names.index(name), :, :N_CHANNELS]
        common, ib, im = grid_match(s, m, spacing)
        metrics, parts = diff_metrics(s, m, ib, im)
        res["lobes"][name] = {"compared_samples": int(common.size), **metrics,
                              "text": "; ".join(parts) or "no sample of the model coincides with the bag's"}
        lift = metrics.get("valve_lift", {}).get("rms_diff", -1.0)
        if lift > worst[1]:
            worst = (name, lift)
    missing = [n for n in names if n not in cs.lobes]
    if missing:
        res["model_lobes_not_in_the_bag"] = missing
    res["text"] = (f"camshaft model of {config_path} ({res['model']}) on the recorded drive trace: "
                   + (f"largest valve-lift rms difference {worst[1]:.3g} mm ({worst[0]})" if worst[0] else
                      "no lobe compared"))
    return res


def analyze_camshaft(bag: BagData, monitor_config=None, model_config: str | None = None,
                     published: dict | None = None, model_overrides=None, model: str | None = None,
                     model_runner=None) -> Analysis:
    """Per lobe analysis of ``bag.camshaft`` (module docstring); ``published``: the publishers' counts for
    the completeness check (:func:`camshaft_completeness`). ``Analysis.summary`` has ``mode``
    'camshaft', the whole-bag keys of the single valve (speed, cycles, completeness, the events of every
    lobe tagged with ``lobe``/``cylinder``/``valvetrain``), ``lobe_summaries`` (per lobe: identity, the
    single-valve summary of its slice) and ``drive_torque`` / ``twist``; ``Analysis.lobes`` the per lobe
    :class:`~.bag_analysis.Analysis` (for the plots and the Rerun view)."""
    cs = _camshaft_of(bag)
    names = cs.lobes
    infos = _lobe_infos(bag.derived, names)
    warnings = list(bag.warnings)
    if model_config and model_runner is None:
        warnings.insert(0, MODEL_NOTE)
    n = cs.samples.shape[1]
    summary: dict[str, Any] = {
        "mode": "camshaft", "bag": str(bag.path), "recovered": bag.recovered, "warnings": warnings,
        "topics": {k: {"type": t, "messages": c} for k, (t, c) in bag.topics.items()},
        "samples": int(n), "blocks": len(cs.blocks), "lobes": list(names), "channels_present": cs.channels_present,
        "derived": bag.derived,
    }
    if model_config and model_runner is None:
        summary["model_comparison"] = {"skipped": True, "text": MODEL_NOTE}
    elif model_config and n >= 2:
        summary["model_comparison"] = mc = compare_camshaft_with_model(bag, model_runner, model_config,
                                                                       model_overrides, model)
        if mc.get("skipped"):
            warnings.insert(0, mc["text"])
    if n < 2:
        summary["note"] = "fewer than 2 samples per lobe: only the recorded events are reported"
        summary["live_events"] = bag.live_events
        return Analysis(bag, None, [], [], None, {}, summary)
    cache: dict = {}
    lobes: dict[str, Analysis] = {}
    lobe_sum: dict[str, dict] = {}
    events: list[dict] = []
    for j, name in enumerate(names):
        ident = lobe_identity(name, infos[name])
        s = cs.samples[j, :, :N_CHANNELS]         # a view: no copy of the stream per lobe
        lb = dataclasses.replace(
            bag, samples=s, blocks=list(cs.blocks), derived=infos[name] or {},
            live_events=[e for e in bag.live_events if isinstance(e, dict) and e.get("lobe") == name],
            channels_present=[c for c in CHANNEL_NAMES if c in cs.channels_present], warnings=[], camshaft=None)
        setup = monitor_setup(lb, monitor_config, orders_cache=cache, recorded_orders=False)
        sub = analyze_data(lb, monitor_config, with_completeness=False, setup=setup)
        lobes[name] = sub
        tw = cs.samples[j, :, CAM_CI["shaft_twist"]]
        load = cs.samples[j, :, CAM_CI["drive_torque"]]
        entry = {**ident, **{k: v for k, v in sub.summary.items() if k not in _BAG_KEYS},
                 "max_twist_deg": float(np.degrees(np.nanmax(np.abs(tw)))) if np.isfinite(tw).any() else None,
                 "peak_load_torque_n_m": float(np.nanmax(load)) if np.isfinite(load).any() else None}
        lobe_sum[name] = entry
        for e in sub.summary.get("events", []):
            events.append({**e, "lobe": name, "cylinder": ident["cylinder"], "valvetrain": ident["valvetrain"],
                           "summary": f"{name}: {e.get('summary', '')}"})
    # the whole stream: lobe 0 on the drive's angle (restart events carry the drive angle)
    drive = drive_samples(bag)
    first = lobes[names[0]]
    spacing = first.cycles.spacing if first.cycles is not None else None
    comp = camshaft_completeness(bag, spacing, published, drive=drive)
    th_d = drive[:, CAM_CI["cam_angle"]]
    t = drive[:, CAM_CI["time"]]
    with np.errstate(invalid="ignore"):
        rpm = cam_rad_s_to_engine_rpm(drive[:, CAM_CI["cam_speed"]])
    levels = {name: (a.status.level if a.status is not None else "STALE") for name, a in lobes.items()}
    rank = {"OK": 0, "WARN": 1, "ERROR": 2, "STALE": 3}
    worst = max(levels.values(), key=lambda lv: rank.get(lv, 3)) if levels else "STALE"
    tw = cs.samples[:, :, CAM_CI["shaft_twist"]]
    summary.update({
        "spacing_deg": math.degrees(spacing) if spacing else None,
        "cam_angle_deg": [math.degrees(float(th_d[0])), math.degrees(float(th_d[-1]))],
        "time_s": [float(t[0]), float(t[-1])], "duration_s": float(t[-1] - t[0]),
        "speed_rpm": {"min": float(np.nanmin(rpm)), "max": float(np.nanmax(rpm)), "mean": float(np.nanmean(rpm))},
        "cycles": first.summary.get("cycles"), "complete_cycles": first.summary.get("complete_cycles"),
        "events": events,
        "event_counts": {k: sum(1 for e in events if e["kind"] == k) for k in sorted({e["kind"] for e in events})},
        "lobes_with_events": {k: sorted({e["lobe"] for e in events if e["kind"] == k})
                              for k in sorted({e["kind"] for e in events})},
        "status": {"level": worst, "lobes": levels,
                   "message": ("every lobe OK" if worst == "OK" else
                               "; ".join(f"{n_}: {lv}" for n_, lv in levels.items() if lv != "OK"))},
        "live_events": bag.live_events,
        "completeness": comp,
        "monitor": (first.summary.get("monitor") or {}) | {"cam_orders_source": "per lobe (its valvetrain)"},
        "live_diagnostics": live_verdicts(bag.diagnostics),
        "drive_torque": _drive_torque_summary(cs, cs.samples, th_d),
        "twist": {"max_deg": float(np.degrees(np.nanmax(np.abs(tw)))) if np.isfinite(tw).any() else None,
                  "max_lobe": names[int(np.nanargmax(np.nanmax(np.abs(tw), axis=1)))] if np.isfinite(tw).any() else None},
        "lobe_summaries": lobe_sum,
    })
    a = Analysis(bag, first.cycles, first.peaks, [e for x in lobes.values() for e in x.events], None,
                 first.harmonics, summary)
    a.lobes = lobes
    return a


def camshaft_summary_text(a: Analysis) -> str:
    """The human summary of a camshaft bag (printed by ``analyze`` and written to summary.txt): the
    stream, the drive torque, then one paragraph per lobe named with its cylinder and valvetrain."""
    from .findings import findings_lines

    s = a.summary
    L = summary_head_lines(s)
    d = s.get("derived") or {}
    L.append(f"camshaft: {len(s['lobes'])} lobes on one stream (camshaft/samples)"
             + (f", {d['camshaft_config']}" if d.get("camshaft_config") else "")
             + (f", shaft modes {', '.join(f'{f:.0f}' for f in d['shaft_eigenfrequencies_hz'][:3])} Hz"
                if d.get("shaft_eigenfrequencies_hz") else ""))
    if "speed_rpm" not in s:
        L.append(f"samples: {s['samples']:,} per lobe; {s.get('note', '')}")
        return "\n".join(L)
    sp = s["speed_rpm"]
    L.append(f"samples: {s['samples']:,} per lobe in {s['blocks']:,} blocks, spacing {s['spacing_deg']:.3g} cam°, "
             f"{s['cycles']} cycles ({s['complete_cycles']} complete), {s['duration_s']:.1f} s, "
             f"{sp['min']:.0f}–{sp['max']:.0f} rpm")
    L += (s.get("completeness") or {}).get("lines") or []
    dt = s.get("drive_torque") or {}
    if dt.get("available"):
        L.append(f"drive torque on the shaft: peak {dt['peak_n_m']:.1f} N·m, min {dt['min_n_m']:.1f} N·m, "
                 f"mean {dt['mean_n_m']:.2f} N·m (rms {dt['rms_n_m']:.1f} N·m, mean power {dt['mean_power_kw']:.2f} kW)"
                 + (f"; over the last revolution ({dt['last_rev_speed_rpm']:.0f} rpm) mean {dt['last_rev_mean_n_m']:.2f} "
                    f"N·m, the lobes' mean load torques sum to {dt['last_rev_sum_lobe_mean_load_n_m']:.2f} N·m"
                    if "last_rev_mean_n_m" in dt else ""))
    tw = s.get("twist") or {}
    if tw.get("max_deg") is not None:
        L.append(f"shaft twist: largest {tw['max_deg']:.4f}° (at {tw['max_lobe']})")
    m = s.get("monitor") or {}
    src = {"recorded": "the live monitor's recorded settings", "override": "--monitor-params",
           "defaults": "the default thresholds"}.get(str(m.get("source")), str(m.get("source")))
    L.append(f"per lobe (offline monitor on each lobe's slice with {src}, the lobe's own Ω, surge and cam spectrum):")
    for name, e in s["lobe_summaries"].items():
        n_ev = len(e.get("events") or [])
        pk = [p for p in e.get("peaks_per_cycle") or [] if p["complete"]]
        head = f"  {lobe_label(e)}: {((e.get('status') or {}).get('level')) or '?'}"
        if pk:
            mins = [p["min_contact_force_open_n"] for p in pk if p["min_contact_force_open_n"] is not None]
            head += (f"; max lift {max(p['max_lift_mm'] or 0 for p in pk):.2f} mm"
                     + (f", min contact force while open {min(mins):.0f} N" if mins else ""))
        if e.get("max_twist_deg") is not None:
            head += f", max twist {e['max_twist_deg']:.4f}°"
        if e.get("peak_load_torque_n_m") is not None:
            head += f", peak load torque {e['peak_load_torque_n_m']:.1f} N·m"
        L.append(head)
        sep = e.get("separation") or {}
        if sep.get("crossed"):
            L.append(f"      separation (float) speed crossed: ~{sep['separation_speed_rpm']:.0f} rpm")
        elif sep.get("float_seen"):
            L.append(f"      float at every recorded speed (from {sep['first_float_rpm']:.0f} rpm)")
        if n_ev:
            L += ["      " + x for x in findings_lines(e["events"], e.get("derived"), m.get("params"), sp["max"])]
        c = e.get("live_vs_offline") or {}
        if c.get("live"):
            L.append(f"      live monitor: {c['live']} events recorded, {c['matched']} found again offline, "
                     f"{c['offline_only']} offline only")
    mc = s.get("model_comparison") or {}
    if mc and not mc.get("skipped"):
        L.append(f"model vs bag: {mc['text']}")
        for name, r in (mc.get("lobes") or {}).items():
            L.append(f"  {name}: {r.get('text', '')}")
    counts = s.get("lobes_with_events") or {}
    L.append("events: " + ("; ".join(f"{k} in {', '.join(v)}" for k, v in counts.items()) if counts else "none in any lobe"))
    st = s.get("status") or {}
    L.append(f"offline verdict at the end: {st.get('level')} ({st.get('message')})")
    return "\n".join(L)
