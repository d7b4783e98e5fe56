"""A measured lift table (CSV: cam angle [deg], lift [mm]) turned into a smooth cam law.

Differentiating measured lift twice amplifies the measurement noise by ~1/Δθ² (at 0.5° spacing
and 5 µm noise, a finite-difference acceleration has ~ 0.07 m/rad² of noise against ~ 0.05 m/rad²
of signal). The table is therefore fitted with a quintic smoothing spline
(``scipy.interpolate.UnivariateSpline``, k = 5, so acceleration and jerk are continuous) whose
smoothing factor is set from the noise: ``s = n σ²`` (the expected sum of squared residuals,
Dierckx, *Curve and Surface Fitting with Splines*, 1993, §5; scipy docs of UnivariateSpline).
σ is given (``noise_mm``) or estimated from the data as the robust spread of the 4th differences
(for a smooth signal on a fine grid Δ⁴y is noise only, with variance 70 σ²).

CSV format: two columns, cam angle [deg] (strictly increasing, span < 360°) and lift [mm] at the
cam follower; an optional header row; ``#`` starts a comment; comma, semicolon, tab or blanks as
separator. Angles are camshaft angles in the twin's convention (0 = firing TDC of the cylinder,
docs/interfaces.md). The table must start and end on the base circle (lift ~ 0).

The result is a :class:`~valvetrain_twin.cam.segments.ValveEvent` with a single ``measured`` segment,
so it is used exactly like an event built from laws (``cam``, ``valve``, ``table``).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..units import DEG, MM
from .segments import Segment, ValveEvent
from .laws import Law

#: fewest rows accepted (a quintic smoothing spline needs a handful of points per feature)
MIN_ROWS = 20
#: base-circle (zero-lift) rows padded on each side of the table before smoothing
PAD_ROWS = 30

_SPLIT = re.compile(r"[,;\t ]+")


def read_lift_table(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read (angle_deg, lift_mm) from a CSV; InputError naming the file and row for every fault."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"lift table {str(p)!r} does not exist", "check the path")
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read lift table {str(p)!r}: {exc}") from None
    ang: list[float] = []
    lift: list[float] = []
    header_seen = False
    for no, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [c for c in _SPLIT.split(line) if c]
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            if not ang and not header_seen:
                header_seen = True  # a header row such as "cam_angle_deg,lift_mm"
                continue
            raise InputError(f"lift table {p.name!r} row {no}: {raw.strip()!r} is not two numbers",
                             "each row must be: cam angle [deg], lift [mm]") from None
        if len(vals) != 2:
            raise InputError(f"lift table {p.name!r} row {no}: expected 2 columns (cam angle deg, lift mm), "
                             f"found {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"lift table {p.name!r} row {no}: NaN or inf in {raw.strip()!r}",
                             "remove or fix the row")
        if ang and vals[0] <= ang[-1]:
            raise InputError(f"lift table {p.name!r} row {no}: cam angle {vals[0]:g} deg is not greater than the "
                             f"previous {ang[-1]:g} deg (angles must increase strictly)", "sort the table")
        ang.append(vals[0])
        lift.append(vals[1])
    if len(ang) < MIN_ROWS:
        raise InputError(f"lift table {p.name!r}: {len(ang)} data rows, need at least {MIN_ROWS}")
    a = np.array(ang)
    if a[-1] - a[0] >= 360.0:
        raise InputError(f"lift table {p.name!r}: angles span {a[-1] - a[0]:g} deg, must span < 360 deg "
                         "(one event, base circle on both sides)")
    return a, np.array(lift)


def estimate_noise(y: np.ndarray) -> float:
    """Robust noise σ of samples ``y`` on a uniform fine grid from the 4th differences (MAD / 0.6745 / √70)."""
    d4 = np.diff(np.asarray(y, dtype=float), 4)
    if d4.size == 0:
        return 0.0
    return float(np.median(np.abs(d4 - np.median(d4))) / 0.6745 / math.sqrt(70.0))


def smooth_lift(angle: np.ndarray, lift: np.ndarray, noise: float | None = None):
    """Quintic smoothing spline of lift [m] against angle [rad] with s = n σ² (σ given or estimated)."""
    from scipy.interpolate import UnivariateSpline

    sigma = estimate_noise(lift) if noise is None else float(noise)
    s = len(angle) * sigma**2
    return UnivariateSpline(angle, lift, k=5, s=s), sigma


def table_event(path: str | os.PathLike, name: str = "measured", rocker_ratio: float = 1.0, lash: float = 0.0,
                noise_mm: float | None = None) -> ValveEvent:
    """A ValveEvent from a measured lift table (see module docstring). ``lash`` [m] valve side."""
    a_deg, l_mm = read_lift_table(path)
    peak = float(np.max(l_mm))
    if not peak > 0:
        raise InputError(f"lift table {Path(path).name!r}: no positive lift")
    for where, v in (("first", l_mm[0]), ("last", l_mm[-1])):
        if abs(v) > 0.05 * peak:
            raise InputError(f"lift table {Path(path).name!r}: {where} row lift {v:g} mm is not on the base circle "
                             f"(> 5 % of the peak {peak:g} mm)", "include some base circle at both ends")
    theta = a_deg * DEG
    x = theta - theta[0]
    width = float(x[-1])
    # the follower is on the base circle (lift 0) outside the table: pad PAD_ROWS exact zeros on each
    # side so that the spline's free ends lie outside the table (no end spike in the acceleration)
    step = float(np.median(np.diff(x)))
    pad = np.arange(1, PAD_ROWS + 1) * step
    xp = np.concatenate([-pad[::-1], x, width + pad])
    yp = np.concatenate([np.zeros(PAD_ROWS), l_mm * MM, np.zeros(PAD_ROWS)])
    sigma = estimate_noise(l_mm * MM) if noise_mm is None else noise_mm * MM
    spline, sigma = smooth_lift(xp, yp, sigma)
    d1, d2, d3 = spline.derivative(1), spline.derivative(2), spline.derivative(3)
    ref = float(np.max(spline(np.linspace(0.0, width, 4001))))
    if not ref > 0:
        raise InputError(f"lift table {Path(path).name!r}: the smoothed lift has no positive peak")

    def unit(u):
        t = np.asarray(u, dtype=float) * width
        return (spline(t) / ref, d1(t) * width / ref, d2(t) * width**2 / ref, d3(t) * width**3 / ref)

    law = Law(f"table:{Path(path).name}", unit, 2, math.nan, math.nan, math.nan,
              f"smoothing spline (k=5, noise {sigma / MM:.3g} mm) of {Path(path).name}", str(path))
    seg = Segment("measured", 0.0, width, 0.0, ref, law)
    ev = ValveEvent(name, float(theta[0]), [seg], rocker_ratio=rocker_ratio, lash=lash, source=str(path))
    ev.noise = sigma  # type: ignore[attr-defined]  # estimated (or given) measurement noise [m]
    return ev


def synthesize_table(event: ValveEvent, path: str | os.PathLike, step_deg: float = 0.5, noise_mm: float = 0.005,
                     margin_deg: float = 6.0, seed: int = 20240501) -> Path:
    """Write a synthetic 'measured' lift table of ``event`` (cam lift + Gaussian noise) as CSV.

    Used to make config/measured_lift_example.csv; the header comment says it is synthetic.
    """
    start = math.degrees(event.open_angle) - margin_deg
    stop = math.degrees(event.open_angle + event.duration) + margin_deg
    ang = np.arange(start, stop + step_deg / 2, step_deg)
    rng = np.random.default_rng(seed)
    lift = event.cam(ang * DEG).lift / MM + rng.normal(0.0, noise_mm, ang.size)
    p = Path(path)
    with p.open("w", encoding="utf-8") as fh:
        fh.write(f"# SYNTHETIC example of a measured cam lift table, not a measurement: the cam lift of the\n"
                 f"# '{event.name}' event of config/dmu_engine.yaml sampled every {step_deg:g} cam deg, plus Gaussian\n"
                 f"# noise sigma = {noise_mm:g} mm (numpy default_rng seed {seed}); made by\n"
                 f"# valvetrain_twin.cam.table.synthesize_table. Cam angle 0 = firing TDC (crank = 2 x cam).\n")
        fh.write("cam_angle_deg,lift_mm\n")
        for a, l in zip(ang, lift):
            fh.write(f"{a:.2f},{l:.4f}\n")
    return p
