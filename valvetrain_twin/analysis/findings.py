"""The engineer's summary of monitor events, shared by ``valvetrain-twin demo`` and ``analyze``.

Events (dicts of :meth:`valvetrain_twin.monitor.Event.to_dict`) are grouped by kind:

* float — count, onset (lowest) engine speed, speed range, cam and crank angle range, worst
  contact force and separation;
* bounce — count, onset speed, speed range, max seating velocity, max bounce height;
* resonance — per cam order k and target (Ω or the spring surge): the speeds at which k·ω met it,
  the order's share of the cam's acceleration spectrum;
* Ω/ω and δ_d = (ω/Ω)² at the top speed against the monitor's thresholds, and the speeds at which
  they are crossed; the final and the worst verdicts.

Display units only (rpm, cam/crank degrees, mm, m/s, N, Hz); no times (sample times are epoch
seconds in a live run). Pure functions, no ROS.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

from ..units import CRANK_PER_CAM, RPM

INDENT = " " * 11


def _f(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def _ok(v: Any) -> bool:
    return math.isfinite(_f(v))


def circular_range(starts: Iterable[float], ends: Iterable[float], period: float) -> tuple[float, float]:
    """Smallest [lo, hi] (mod ``period``) covering intervals [s_i, e_i] given mod ``period``: values are
    unwrapped around the median start, so a range across 0 reads e.g. 350–10, not 0–360."""
    s = [x % period for x in starts]
    e = [x % period for x in ends]
    if not s:
        return math.nan, math.nan
    ref = sorted(s)[len(s) // 2]
    unwrap = lambda v: ref + ((v - ref + period / 2) % period) - period / 2  # noqa: E731
    lo = min(unwrap(x) for x in s)
    his = []
    for a, b in zip(s, e):
        ua = unwrap(a)
        ub = ua + ((b - a) % period)
        his.append(ub)
    hi = max(his)
    return lo % period, hi % period


def _range(vals: list[float], fmt: str = "{:.0f}") -> str:
    vals = [v for v in vals if _ok(v)]
    if not vals:
        return "n/a"
    lo, hi = min(vals), max(vals)
    return fmt.format(lo) if fmt.format(lo) == fmt.format(hi) else f"{fmt.format(lo)}–{fmt.format(hi)}"


def _by_kind(events: Iterable[Mapping]) -> dict[str, list[Mapping]]:
    out: dict[str, list[Mapping]] = {}
    for e in events:
        out.setdefault(str(e.get("kind", "event")), []).append(e)
    return out


def float_lines(ev: list[Mapping]) -> list[str]:
    sp = [_f(e.get("speed_rpm")) for e in ev]
    cam = circular_range([_f(e["cam_start_deg"]) for e in ev], [_f(e["cam_end_deg"]) for e in ev], 360.0)
    crank = circular_range([_f(e["crank_start_deg"]) for e in ev], [_f(e["crank_end_deg"]) for e in ev], 720.0)
    fmin = [_f(e.get("min_contact_force_n")) for e in ev if _ok(e.get("min_contact_force_n"))]
    seps = [(_f(e.get("max_separation_m")), _f(e.get("speed_rpm"))) for e in ev if _ok(e.get("max_separation_m"))]
    spans = [_f(e.get("span_cam_deg")) for e in ev if _ok(e.get("span_cam_deg"))]
    L = [f"float      {len(ev)} event(s); onset {min(sp):.0f} rpm, speeds {_range(sp)} rpm; "
         f"cam {cam[0]:.1f}–{cam[1]:.1f}° (crank {crank[0]:.1f}–{crank[1]:.1f}°)"]
    worst = []
    if spans:
        worst.append(f"longest {max(spans):.1f} cam°")
    if seps:
        s, at = max(seps)
        # max(valve − kinematic lift, 0): recordings made before the clamp can carry negative values
        worst.append(f"max separation {max(s, 0.0) * 1e3:.3f} mm (at {at:.0f} rpm)")
    if fmin:
        worst.append(f"min contact force {min(fmin):.1f} N")
    if worst:
        L.append(INDENT + "worst: " + ", ".join(worst))
    return L


def bounce_lines(ev: list[Mapping]) -> list[str]:
    sp = [_f(e.get("speed_rpm")) for e in ev]
    vs = [(_f(e.get("seating_velocity_m_s")), _f(e.get("speed_rpm"))) for e in ev if _ok(e.get("seating_velocity_m_s"))]
    hs = [(_f(e.get("bounce_height_m")), _f(e.get("speed_rpm"))) for e in ev if _ok(e.get("bounce_height_m"))]
    bits = [f"bounce     {len(ev)} event(s); onset {min(sp):.0f} rpm, speeds {_range(sp)} rpm"]
    if vs:
        v, at = max(vs)
        bits.append(f"max seating velocity {v:.2f} m/s (at {at:.0f} rpm)")
    if hs:
        h, at = max(hs)
        bits.append(f"max bounce height {h * 1e3:.3f} mm (at {at:.0f} rpm)")
    idx = [int(_f(e.get("bounce_index"))) for e in ev if _ok(e.get("bounce_index"))]
    if idx and max(idx) > 1:
        bits.append(f"up to {max(idx)} bounces per closing")
    return [bits[0]] + ([INDENT + ", ".join(bits[1:])] if len(bits) > 1 else [])


def resonance_lines(ev: list[Mapping], params: Mapping | None = None, max_orders: int = 10) -> list[str]:
    groups: dict[tuple[int, str], list[Mapping]] = {}
    for e in ev:
        groups.setdefault((int(_f(e.get("order")) if _ok(e.get("order")) else 0), str(e.get("target"))), []).append(e)
    weighed = any(_ok(e.get("relative_amplitude")) for e in ev)
    head = f"resonance  {len(ev)} event(s) at {len(groups)} cam order(s)"
    if params:
        head += (f" (band ±{_f(params.get('resonance_band_pct')):g} %, orders ≤ {params.get('harmonic_max')}"
                 + (f", weighed: ≥ {_f(params.get('harmonic_min_pct')):g} % of the strongest cam order)"
                    if weighed else ", not weighed by the cam spectrum)"))
    L = [head]
    names = {"surge": "spring surge", "eigenfrequency": "valvetrain Ω"}
    keys = sorted(groups, key=lambda kt: (kt[1], kt[0]))
    for (k, tgt) in keys[:max_orders]:
        g = groups[(k, tgt)]
        speeds = ", ".join(f"{_f(e.get('speed_rpm')):.0f}" for e in g[:6]) + (" ..." if len(g) > 6 else "")
        amp = _f(g[0].get("relative_amplitude"))
        a = f"; amplitude {amp * 100:.0f} % of the strongest order" if math.isfinite(amp) else ""
        f_t = _f(g[0].get("target_hz"))
        met = (f"met at {60.0 * CRANK_PER_CAM * f_t / k:.0f} rpm, " if k > 0 and math.isfinite(f_t) else "")
        L.append(f"{INDENT}k={k:<3} {k}·ω = {names.get(tgt, tgt)} {f_t:.0f} Hz: {met}flagged at {speeds} rpm{a}")
    if len(keys) > max_orders:
        L.append(f"{INDENT}... {len(keys) - max_orders} more order(s) in the events")
    return L


def ratio_lines(derived: Mapping | None, top_rpm: float, params: Mapping | None) -> list[str]:
    """Ω/ω and δ_d at the top speed against the thresholds, and where they are crossed."""
    d = derived or {}
    Om = _f(d.get("omega_n_rad_s"))
    if not (math.isfinite(Om) and Om > 0 and _ok(top_rpm) and top_rpm > 0):
        return []
    p = params or {}
    rmin = _f(p.get("omega_ratio_min", 10.0))
    dlim = _f(p.get("delta_d_limit", 1e-4))
    w = top_rpm * RPM / CRANK_PER_CAM
    ratio, dd = Om / w, (w / Om) ** 2
    rpm_of = lambda w_cam: w_cam * CRANK_PER_CAM / RPM  # noqa: E731
    r_txt = (f"below {rmin:g} from {rpm_of(Om / rmin):.0f} rpm" if ratio < rmin else f"min {rmin:g}: ok")
    d_txt = (f"note: above {dlim:g} from {rpm_of(Om * math.sqrt(dlim)):.0f} rpm, cam law adequacy, not an alarm"
             if dd > dlim else f"below the note level {dlim:g}")
    return [f"at top speed {top_rpm:.0f} rpm: Ω/ω = {ratio:.1f} ({r_txt}); δ_d = (ω/Ω)² = {dd:.2e} ({d_txt})"]


def verdict_rank(level: str, message: str = "") -> float:
    """Severity of a monitor verdict for "worst": OK < WARN < ERROR (bounce) < ERROR (float); STALE -1
    (no verdict: input stopped)."""
    r = {"OK": 0.0, "WARN": 1.0, "ERROR": 2.0}.get(level, -1.0)
    return r + (0.5 if r == 2.0 and "float" in message else 0.0)


def verdict_lines(final: Mapping | None, worst: Mapping | None, label: str = "verdict") -> list[str]:
    def one(v):
        if not v:
            return "n/a"
        msg = str(v.get("message", ""))
        if len(msg) > 110:
            msg = msg[:107] + "..."
        return f"{v.get('level')} ({msg})" if msg else str(v.get("level"))

    return [f"{label}: final {one(final)}", f"{' ' * len(label)}  worst {one(worst)}"]


def valvetrain_line(derived: Mapping | None) -> list[str]:
    d = derived or {}
    bits = []
    if _ok(d.get("f_n_hz")):
        bits.append(f"f_n {_f(d['f_n_hz']):.0f} Hz (Ω {_f(d.get('omega_n_rad_s')):.0f} rad/s)")
    if _ok(d.get("surge_hz")):
        bits.append(f"spring surge {_f(d['surge_hz']):.0f} Hz")
    if _ok(d.get("qs_separation_speed_rpm")):
        bits.append(f"quasi-static separation {_f(d['qs_separation_speed_rpm']):.0f} rpm")
    if not bits and not d.get("valve"):
        return []
    return [f"valvetrain: {d.get('valve', '?')} valve, {d.get('model', '?')} model; " + ", ".join(bits)]


def restart_line(ev: list[Mapping]) -> str:
    """sim_node's restarts (not monitor verdicts): how many, why, and from which state."""
    why: dict[str, int] = {}
    for e in ev:
        why[str(e.get("reason", "?"))] = why.get(str(e.get("reason", "?")), 0) + 1
    states = sorted({str(e.get("start_state", "?")) for e in ev})
    return (f"restarts   {len(ev)} of the dynamics by sim_node ({', '.join(f'{k} {n}' for k, n in sorted(why.items()))}),"
            f" from the {' / '.join(states)}; not a verdict")


def findings_lines(events: Iterable[Mapping], derived: Mapping | None = None, params: Mapping | None = None,
                   top_rpm: float = math.nan) -> list[str]:
    """The grouped summary of ``events`` (see module docstring) as lines."""
    g = _by_kind(events)
    L: list[str] = []
    if not any(v for k, v in g.items() if k != "restart"):
        L.append("events     none (no float, bounce or resonance)")
    if g.get("float"):
        L += float_lines(g["float"])
    if g.get("bounce"):
        L += bounce_lines(g["bounce"])
    if g.get("resonance"):
        L += resonance_lines(g["resonance"], params)
    if g.get("omega_ratio"):
        e = g["omega_ratio"][0]
        L.append(f"Ω/ω low    {len(g['omega_ratio'])} event(s), first at {_f(e.get('speed_rpm')):.0f} rpm "
                 f"(Ω/ω = {_f(e.get('omega_ratio')):.2f} < {_f(e.get('threshold')):g})")
    if g.get("restart"):
        L.append(restart_line(g["restart"]))
    other = [k for k in g if k not in ("float", "bounce", "resonance", "omega_ratio", "restart")]
    for k in other:
        L.append(f"{k:<10} {len(g[k])} event(s)")
    L += ratio_lines(derived, top_rpm, params)
    return L


def brief_line(events: Iterable[Mapping]) -> str:
    """One line of ``events`` by kind, the worst of each (a camshaft lobe in the demo's report): "float 7
    from 2470 rpm (max separation 0.600 mm); bounce 3 (max seating velocity 0.70 m/s); resonance 2 at
    k=14"; "none" without verdicts (sim_node's restarts are left out)."""
    g = _by_kind(e for e in events if e.get("kind") != "restart")
    parts = []
    for kind, ev in sorted(g.items(), key=lambda kv: ({"float": 0, "bounce": 1, "resonance": 2}.get(kv[0], 3), kv[0])):
        sp = [_f(e.get("speed_rpm")) for e in ev if _ok(e.get("speed_rpm"))]
        txt = f"{kind} {len(ev)}" + (f" from {min(sp):.0f} rpm" if sp and kind != "resonance" else "")
        if kind == "float":
            seps = [_f(e.get("max_separation_m")) for e in ev if _ok(e.get("max_separation_m"))]
            if seps:
                txt += f" (max separation {max(max(seps), 0.0) * 1e3:.3f} mm)"
        elif kind == "bounce":
            vs = [_f(e.get("seating_velocity_m_s")) for e in ev if _ok(e.get("seating_velocity_m_s"))]
            if vs:
                txt += f" (max seating velocity {max(vs):.2f} m/s)"
        elif kind == "resonance":
            ks = sorted({int(_f(e.get("order"))) for e in ev if _ok(e.get("order"))})
            if ks:
                txt += " at k=" + ", ".join(str(k) for k in ks[:6]) + (" ..." if len(ks) > 6 else "")
        parts.append(txt)
    return "; ".join(parts) if parts else "none"
