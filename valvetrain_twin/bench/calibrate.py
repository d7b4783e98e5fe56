"""``calibrate``: fit chosen config parameters (YAML paths) to a bench bag with ``scipy.optimize.least_squares``.

Residuals: model − measured of the fitted channels (default: every measured one of lift, velocity,
acceleration, forces) at the paired samples of :func:`valvetrain_twin.bench.compare.paired` (the
model on the bag's own speed trace; the first ``skip_cycles`` cycles left out), each channel divided
by a scale: first its measured RMS (so that channels of different units weigh alike), then — a
second fit started from the first — its own residual RMS at the first fit's solution (so that
each channel weighs by the inverse of its noise; the estimate is then the weighted least-squares one).

Bounds: per parameter, the range its loader accepts (found by asking the loader itself: the value is
set far out and the ConfigError's "must be > lo and <= hi" read back; an open end moved in by 1e-9
relative), else (0, inf) for a positive start value, else none — the report says which.

Uncertainty (Seber & Wild, "Nonlinear Regression", 1989, §2.1 and §5.1): with J the Jacobian of the
weighted residuals at the solution, s² = Σr²/(n − p) and C = s²·(JᵀJ)⁻¹, the estimate's standard
error is √C_ii, its 95 % interval ± t(0.975, n − p)·√C_ii, and the correlations C_ij/√(C_ii C_jj).
The correlations come from the pseudo-inverse on the identifiable subspace.
**Identifiability**: a parameter whose scaled sensitivity column ‖J_i‖·|p_i| is below 1e-6 of the
largest one, or whose interval is wider than ±50 % of its value, or whose correlation with another
exceeds 0.995, is reported as *not identifiable* (no value: the calibrated config keeps the start
value there); the reason says which.
"""

from __future__ import annotations

import io
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..contract import CHANNEL_INDEX
from ..errors import ConfigError, InputError, TwinError

CI = CHANNEL_INDEX


def _get(data, parts):
    node = data
    for p in parts:
        if isinstance(node, list):
            node = node[int(p)]
        elif isinstance(node, dict) and p in node:
            node = node[p]
        else:
            return None
    return node


def loader_bounds(config: str, overrides, path: str, valve: str) -> tuple[float, float, str]:
    """(lo, hi, source) of the YAML ``path`` as :func:`load_valvetrain` accepts it (module docstring)."""
    from ..config import load_config
    from ..dynamics import load_valvetrain

    lo, hi, lo_open, hi_open = -math.inf, math.inf, False, False
    found = False
    for probe in (1e30, -1e30):
        try:
            cfg, _ = load_config(config, list(overrides or []) + [f"{path}={probe:.1e}"])
            load_valvetrain(cfg, valve)
        except ConfigError as exc:
            if exc.path != path:
                continue
            for op, num in re.findall(r"([<>]=?) (-?[0-9.]+(?:e[+-]?[0-9]+)?)", exc.message.split("must be", 1)[-1]):
                v = float(num)
                found = True
                if op.startswith(">"):
                    lo, lo_open = v, op == ">"
                else:
                    hi, hi_open = v, op == "<"
    if not found:
        return -math.inf, math.inf, "none from the loader"
    if lo_open:
        lo = lo + 1e-9 * max(1.0, abs(lo))
    if hi_open:
        hi = hi - 1e-9 * max(1.0, abs(hi))
    return lo, hi, "loader"


@dataclass
class Estimate:
    path: str
    start: float
    value: float | None
    std_error: float | None
    ci95: tuple[float, float] | None
    bounds: tuple[float, float]
    bounds_source: str
    identifiable: bool
    reason: str = ""
    sensitivity: float = 0.0       # ‖J_i‖·|p| (weighted residual units per relative change)


@dataclass
class Calibration:
    estimates: list[Estimate]
    correlation: list[list[float | None]]
    channels: list[str]
    residual_before: dict
    residual_after: dict
    cost_before: float
    cost_after: float
    n_residuals: int
    evaluations: int
    seconds: float
    model: str
    valve: str
    overrides: list[str] = field(default_factory=list)
    message: str = ""

    def lines(self) -> list[str]:
        L = [f"calibration of {len(self.estimates)} parameter(s) of the {self.valve} valve ({self.model} model) on "
             f"{', '.join(self.channels)}: {self.n_residuals:,} residuals, {self.evaluations} model runs, "
             f"{self.seconds:.1f} s ({self.message})"]
        for e in self.estimates:
            if e.identifiable:
                L.append(f"  {e.path} = {e.value:.6g} (95 % CI {e.ci95[0]:.6g} .. {e.ci95[1]:.6g}, "
                         f"± {100 * (e.ci95[1] - e.value) / abs(e.value):.2g} %; start {e.start:.6g}; "
                         f"bounds {e.bounds[0]:.3g} .. {e.bounds[1]:.3g} from {e.bounds_source})")
            else:
                L.append(f"  {e.path}: NOT IDENTIFIABLE from this data ({e.reason}); kept at {e.start:.6g}")
        ok = [e for e in self.estimates if e.identifiable]
        if len(ok) > 1:
            idx = [i for i, e in enumerate(self.estimates) if e.identifiable]
            short = lambda k: ".".join(self.estimates[k].path.split(".")[-2:])  # noqa: E731
            pairs = [f"{short(i)} / {short(j)} "
                     f"{self.correlation[i][j]:+.3f}" for a, i in enumerate(idx) for j in idx[a + 1:]]
            L.append("  correlations: " + "; ".join(pairs))
        for ch in self.channels:
            b, a = self.residual_before[ch], self.residual_after[ch]
            L.append(f"  {ch}: residual RMS {b['rms']:.4g} -> {a['rms']:.4g} {b['unit']}")
        return L


def _t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, max(1, dof)))


def calibrate(bag_or_path, config: str, fit: list[str], overrides=None, model: str | None = None,
              channels: list[str] | None = None, skip_cycles: int = 1, max_nfev: int = 60) -> Calibration:
    """Fit the YAML paths ``fit`` (module docstring). Raises TwinError on an unusable request."""
    from scipy.optimize import least_squares

    from ..analysis.bag_analysis import load_bag
    from ..config import load_config
    from .compare import COMPARED, paired

    t0 = time.perf_counter()
    bag = load_bag(bag_or_path) if not hasattr(bag_or_path, "samples") else bag_or_path
    overrides = list(overrides or [])
    cfg, _ = load_config(config, overrides)
    if not fit:
        raise InputError("--fit: no parameter given", "e.g. --fit valvetrains.exhaust.springs.0.rate_n_per_mm")
    starts = []
    for p in fit:
        v = _get(cfg, p.split("."))
        if v is None:
            raise ConfigError(f"--fit {p}: no such value in {config}", "give the dotted YAML path of a number "
                              "(e.g. valvetrains.exhaust.train.damping_n_s_per_m)", path=p)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"--fit {p} = {v!r}: not a number", path=p)
        starts.append(float(v))
    if len(set(fit)) != len(fit):
        raise InputError("--fit names a parameter twice")
    x0 = np.array(starts)
    s0, m0, sp, model_name, valve = paired(bag, config, overrides, model, skip_cycles)
    unit = {n: u for n, _k, u in COMPARED}
    kshow = {n: k for n, k, _u in COMPARED}
    avail = [n for n, _k, _u in COMPARED if np.isfinite(s0[:, CI[n]]).sum() > 2 and np.isfinite(m0[:, CI[n]]).any()]
    chans = channels or avail
    bad = [c for c in chans if c not in avail]
    if bad:
        raise InputError(f"--channels {bad[0]}: not measured in the bag (or not a model output)",
                         f"measured: {', '.join(avail) or 'none'}")
    meas = {c: s0[:, CI[c]] for c in chans}
    bounds = [loader_bounds(config, overrides, p, valve) for p in fit]
    lo = np.array([b[0] if b[2] == "loader" else (0.0 if x > 0 else -np.inf) for b, x in zip(bounds, x0)])
    hi = np.array([b[1] for b in bounds])
    src = [b[2] if b[2] == "loader" else ("(0, inf): positive start value" if x > 0 else "none") for b, x in zip(bounds, x0)]
    for p, x, a, b in zip(fit, x0, lo, hi):
        if not a <= x <= b:
            raise ConfigError(f"--fit {p} = {x:g} is outside its bounds {a:g} .. {b:g}", path=p)
    evals = [0]
    n_ref = s0.shape[0]

    def model_rows(x):
        ov = overrides + [f"{p}={float(v):.17e}" for p, v in zip(fit, x)]
        evals[0] += 1
        try:
            s, m, *_ = paired(bag, config, ov, model, skip_cycles)
        except ConfigError as exc:
            raise TwinError(f"calibrate: the fit reached a value the config refuses ({exc.message})",
                            "fit fewer parameters or start closer") from None
        if s.shape[0] != n_ref:
            raise TwinError("calibrate: the model's sample count changed during the fit")
        return m

    def resid(x, scale):
        m = model_rows(x)
        parts = []
        for c in chans:
            d = (m[:, CI[c]] - meas[c]) / scale[c]
            parts.append(np.where(np.isfinite(d), d, 0.0))
        return np.concatenate(parts)

    def rms_by_channel(m):
        return {c: {"rms": float(np.sqrt(np.nanmean(((m[:, CI[c]] - meas[c]) * kshow[c]) ** 2))), "unit": unit[c]}
                for c in chans}

    before = rms_by_channel(m0)
    scale1 = {c: float(np.sqrt(np.nanmean(meas[c] ** 2))) or 1.0 for c in chans}
    xs = np.where(x0 != 0, np.abs(x0), 1.0)          # a start value of 0: steps of order 1 in its unit
    kw = dict(bounds=(lo, hi), x_scale=xs, diff_step=1e-4, max_nfev=max_nfev, method="trf")
    r1 = least_squares(resid, x0, args=(scale1,), **kw)
    m1 = model_rows(r1.x)
    scale2 = {c: float(np.sqrt(np.nanmean((m1[:, CI[c]] - meas[c]) ** 2))) or scale1[c] for c in chans}
    scale2 = {c: max(v, 1e-9 * scale1[c]) for c, v in scale2.items()}
    r2 = least_squares(resid, r1.x, args=(scale2,), **kw)
    x = r2.x
    J = r2.jac
    n, p = J.shape
    res0 = resid(x0, scale2)
    mfin = model_rows(x)
    after = rms_by_channel(mfin)
    s2 = float(np.sum(r2.fun ** 2) / max(1, n - p))
    sens = np.linalg.norm(J, axis=0) * np.maximum(np.abs(x), 1e-300)
    top = float(sens.max()) if sens.size else 0.0
    ident = sens > 1e-6 * top if top > 0 else np.zeros(p, dtype=bool)
    C = np.full((p, p), np.nan)
    if ident.any():
        Ji = J[:, ident]
        Ci = s2 * np.linalg.pinv(Ji.T @ Ji)
        ii = np.flatnonzero(ident)
        C[np.ix_(ii, ii)] = Ci
    sd = np.sqrt(np.clip(np.diag(C), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        R = C / np.outer(sd, sd)
    tq = _t975(n - p)
    est = []
    for i, path in enumerate(fit):
        reason = ""
        if not ident[i]:
            reason = "the fitted channels do not change with it (zero sensitivity)"
        elif not math.isfinite(sd[i]) or tq * sd[i] > 0.5 * abs(x[i]):
            reason = f"its 95 % interval is ±{100 * tq * sd[i] / abs(x[i]):.0f} % of the value"
        else:
            for j in range(p):
                if j != i and ident[j] and abs(R[i, j]) > 0.995:
                    reason = f"correlated {R[i, j]:+.3f} with {fit[j]}"
                    break
        ok = not reason
        est.append(Estimate(path, float(x0[i]), float(x[i]) if ok else None, float(sd[i]) if ok else None,
                            (float(x[i] - tq * sd[i]), float(x[i] + tq * sd[i])) if ok else None,
                            (float(lo[i]), float(hi[i])), src[i], ok, reason, float(sens[i])))
    corr = [[(float(R[i, j]) if math.isfinite(R[i, j]) else None) for j in range(p)] for i in range(p)]
    return Calibration(est, corr, chans, before, after, float(0.5 * np.sum(res0 ** 2)), float(r2.cost), n, evals[0],
                       time.perf_counter() - t0, model_name, valve, overrides, r2.message)


def write_calibrated(config: str, out: str, cal: Calibration) -> None:
    """Write ``config`` with the identifiable estimates set (comments kept where ruamel.yaml is
    installed, else a plain YAML dump), headed by a comment that says what was fitted to what."""
    import yaml

    text = Path(config).read_text(encoding="utf-8")
    head = ["# calibrated by `valvetrain-twin calibrate` from " + str(config)]
    for e in cal.estimates:
        head.append(f"#   {e.path}: " + (f"{e.start:.6g} -> {e.value:.6g} (95 % CI {e.ci95[0]:.6g} .. {e.ci95[1]:.6g})"
                                       if e.identifiable else f"not identifiable ({e.reason}), kept {e.start:.6g}"))
    for ch in cal.channels:
        head.append(f"#   residual RMS {ch}: {cal.residual_before[ch]['rms']:.4g} -> {cal.residual_after[ch]['rms']:.4g} "
                    f"{cal.residual_before[ch]['unit']}")
    try:
        from ruamel.yaml import YAML

        ry = YAML()
        ry.preserve_quotes = True
        data = ry.load(text)
        for e in cal.estimates:
            if e.identifiable:
                _set(data, e.path.split("."), float(e.value))

        buf = io.StringIO()
        ry.dump(data, buf)
        body = buf.getvalue()
    except ImportError:  # pragma: no cover - ruamel.yaml comes with rosbags
        data = yaml.safe_load(text)
        for e in cal.estimates:
            if e.identifiable:
                _set(data, e.path.split("."), float(e.value))
        body = yaml.safe_dump(data, sort_keys=False)
    try:
        Path(out).write_text("\n".join(head) + "\n" + body, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"--out {out!r}: cannot write the file ({exc.strerror or exc})", "choose a writable path") from None


def _set(data, parts, value):
    node = data
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
