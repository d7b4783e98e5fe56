"""The paper's Figs 8 and 12: cam acceleration "considering dynamic effects" from the 1-DOF model.

For the cycloidal (Fig 8) and the modified-trapezoidal (Fig 12) cam with x0 = 15, 20, 25 mm and
β0 = π (rise π/2, return π/2), the reduced 1-DOF model of config/paper_fig2b.yaml (Fig 2b, eqs 1–7)
is run to its settled cycle at the engine's rated speed and the valve acceleration is shown as
x'' = a/ω² [mm/rad²] (the paper's unit) beside the kinematic x''. The model parameters are printed
on each figure.

``valvetrain-twin figures --config FILE --set key=value`` replaces the shipped paper_fig2b.yaml: the
valvetrain used is ``paper`` when the file has it, else the only one of the file; its event's rise and
return laws and rise lift are set per figure and curve, everything else (ramps, angles, the train)
comes from the file.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

PAPER_X0_MM = (15.0, 20.0, 25.0)
FIGS = ((8, "cycloidal"), (12, "modified-trapezoidal"))


#: the valvetrain (and event) of config/paper_fig2b.yaml
PAPER_VALVE = "paper"


def figure_config(args=None) -> tuple[dict, str, Path]:
    """(config, valve, path) of Figs 8 and 12: ``args.config`` (default the shipped paper_fig2b.yaml)
    with ``args.overrides`` (--set) applied, checked by loading the valvetrain once. The valve is
    ``paper`` when defined, else the only valvetrain of the file; anything else is a ConfigError."""
    from ..config import load_config
    from ..dynamics import load_valvetrain
    from ..errors import ConfigError

    cfg, path = load_config(getattr(args, "config", None), getattr(args, "overrides", None),
                            default="paper_fig2b.yaml")
    vts = v if isinstance(v := cfg.get("valvetrains"), dict) else {}
    if PAPER_VALVE in vts or not vts:
        valve = PAPER_VALVE  # (no valvetrains: load_valvetrain names the missing section)
    elif len(vts) == 1:
        valve = next(iter(vts))
    else:
        raise ConfigError(f"{path}: Figs 8 and 12 need one valvetrain, the config defines {len(vts)}: "
                          f"{', '.join(map(str, vts))}", "use config/paper_fig2b.yaml or a file with one valvetrain "
                          "(or one named 'paper')", path="valvetrains")
    ev = (cfg.get("events") or {}).get(valve) if isinstance(cfg.get("events"), dict) else None
    if isinstance(ev, dict) and not (isinstance(ev.get("rise"), dict) and isinstance(ev.get("return"), dict)):
        raise ConfigError(f"events.{valve}: Figs 8 and 12 set the rise and return laws, the event has none "
                          f"(a lift_table event?)", "use an event with rise: and return: sections",
                          path=f"events.{valve}")
    load_valvetrain(cfg, valve)
    return cfg, valve, path


def _with_law(cfg: dict, valve: str, law: str, x0_mm: float) -> dict:
    c = copy.deepcopy(cfg)
    ev = c["events"][valve]
    ev["rise"]["law"] = law
    ev["return"]["law"] = law
    ev["rise"]["lift_mm"] = float(x0_mm)
    ev["return"].pop("lift_mm", None)  # the return falls by what the rise (and ramps) lifted
    return c


def dynamic_acceleration(cfg: dict, law: str, x0_mm: float, rpm: float, spacing_deg: float = 0.25,
                         valve: str = PAPER_VALVE):
    """(φ [rad] over the event, dynamic x'' [m/rad²], kinematic x'' [m/rad²], derived, summary) for one cam
    (event ``valve`` of ``cfg`` with ``law`` for rise and return and rise lift ``x0_mm``)."""
    from ..dynamics import load_valvetrain, simulate

    vt = load_valvetrain(_with_law(cfg, valve, law, x0_mm), valve)
    res = simulate(vt, "1dof", rpm, spacing_deg=spacing_deg)
    w = rpm * math.pi / 60.0
    th = np.mod(res.column("cam_angle") - vt.event.open_angle, 2 * math.pi)
    o = np.argsort(th)
    th = th[o]
    a = res.column("valve_acceleration")[o] / w ** 2
    kin = vt.event.valve(th + vt.event.open_angle).acceleration
    m = th <= vt.event.duration + 1e-9
    return th[m], a[m], kin[m], res.derived, res.summary()


def dynamic_figure(cfg: dict, valve: str, cfg_path: Path, no: int, law: str, rpm: float):
    """One of Figs 8 / 12 as a matplotlib Figure, in the style of Figs 5-7 (title "Fig. N — ...", ticks
    every π/8, β0/2 dotted, grid, legend titled "max. cam lift"); the model parameters as a line of
    text under the axes, clear of the curves."""
    from .cam_figures import _LAW_LABEL, _pi_ticks, _plt

    plt = _plt()
    red = (cfg["valvetrains"][valve] or {}).get("reduced") or {}
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    d: dict = {}
    handles = []
    for i, (x0, col) in enumerate(zip(PAPER_X0_MM, ("C0", "C1", "C2"))):
        th, a, kin, d, s = dynamic_acceleration(cfg, law, x0, rpm, valve=valve)
        k = ax.plot(th, kin * 1e3, color=col, lw=0.9, ls="--", label="kinematic x'' (dashed)")[0]
        handles.append(ax.plot(th, a * 1e3, color=col, lw=1.8,
                               label=f"x0 = {x0:g} mm" + (" (float)" if s["float"] else ""))[0])
        if i == 0:
            kin_handle = k
    span = float(th[-1]) if th.size else math.pi
    ax.axvline(span / 2, color="0.5", lw=0.8, ls=":", gid="reference")
    ax.axhline(0.0, color="0.3", lw=0.6, gid="reference")
    _pi_ticks(ax, span)
    ax.set_xlim(0, span)
    ax.set_xlabel("cam angle φ [rad]")
    ax.set_ylabel("x'' = a/ω² [mm/rad²]")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles + [kin_handle], title="max. cam lift", loc="best", fontsize=8)
    ax.set_title(f"Fig. {no} — Lifting acceleration of a {_LAW_LABEL[law]} with dynamic effects\n"
                 f"1-DOF model at {rpm:g} rpm: solid dynamic a/ω², dashed kinematic x''", fontsize=10.5)
    w = rpm * math.pi / 60.0
    b3 = f"b3 = {red['train_damping_n_s_per_m']:g} N·s/m, " if "train_damping_n_s_per_m" in red else ""
    txt = (f"{cfg_path.name}, valvetrain {valve}: m_rv = {d['m_rv_kg']:.3g} kg, k_r = {d['k_r_n_m'] / 1e3:.4g} N/mm, "
           f"k_rv = {d['k_rv_n_m'] / 1e3:.4g} N/mm, F0 = {d['preload_n']:.4g} N\n"
           f"{b3}f = {d['f_n_hz']:.0f} Hz (eq 2), "
           f"δ_d = (ω/Ω)² = {(w / d['omega_n_rad_s']) ** 2:.1e} (eq 9), "
           + ("β0 = π" if abs(span - math.pi) < 1e-6 else f"event {math.degrees(span):.0f} cam deg"))
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    fig.text(0.01, 0.01, txt, fontsize=7, va="bottom", ha="left", color="0.25")
    return fig


def draw_dynamic_figures(out_dir, args=None, rpm: float | None = None, config=None) -> list[Path]:
    """Draw Figs 8 and 12 into ``out_dir``; returns the PNG paths. ``args.dpi`` is used when given, and
    ``args.config`` / ``args.overrides`` as in :func:`figure_config` (``config``: its result, if already made)."""
    from .cam_figures import _plt

    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg, valve, cfg_path = config if config is not None else figure_config(args)
    eng = e if isinstance(e := cfg.get("engine"), dict) else {}
    rpm = float(rpm or eng.get("rated_speed_rpm", 2100.0))
    dpi = int(getattr(args, "dpi", 120) or 120)
    paths = []
    for no, law in FIGS:
        fig = dynamic_figure(cfg, valve, cfg_path, no, law, rpm)
        p = out / f"fig{no:02d}_{law.replace('-', '_')}_dynamic_acceleration.png"
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        paths.append(p)
    return paths
