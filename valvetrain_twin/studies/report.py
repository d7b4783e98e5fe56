"""What a person reads from a study: the ranked table, a flat CSV, main-effect plots and, for a Monte
Carlo, the distribution of the separation speed with its 1st percentile; the Figure."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from .evaluate import RESPONSES

#: responses shown in the ranked table and the main-effect plots, in order
MAIN = ("separation_speed_rpm", "min_contact_force_rated_n", "min_contact_force_overspeed_n",
        "max_seating_velocity_m_s", "max_bounces_per_cycle", "max_spring_force_n", "max_drive_torque_n_m",
        "lift_area_mm_crank_deg", "max_lift_mm")
_SHORT = {"separation_speed_rpm": ("sep", "rpm"), "min_contact_force_rated_n": ("Fc@rated", "N"),
          "min_contact_force_overspeed_n": ("Fc@over", "N"), "max_seating_velocity_m_s": ("v_seat", "m/s"),
          "max_bounces_per_cycle": ("bnc", "/cyc"), "max_spring_force_n": ("Fspr", "N"),
          "max_drive_torque_n_m": ("T_max", "N*m"), "lift_area_mm_crank_deg": ("area", "mm*deg"),
          "max_lift_mm": ("lift", "mm")}


def factor_names(ds) -> list[str]:
    return list(json.loads(ds.attrs["factors"]))


def _sep_key(ds) -> np.ndarray:
    """Separation speed for ranking: a design that does not float in the study's speeds ranks above all."""
    sep = ds["separation_speed_rpm"].values.astype(float)
    found = ds["separation_found"].values
    return np.where((found > 0.5) | ~np.isfinite(found), sep, np.inf)


def rank(ds, by: str = "separation_speed_rpm") -> np.ndarray:
    """Design indices of the valid, finished designs, best first by ``by`` (its ``better`` direction),
    ties broken by the lower max seating velocity."""
    if by not in RESPONSES:
        raise InputError(f"--rank-by {by!r}: not a response", f"choose one of: {', '.join(RESPONSES)}")
    ok = np.flatnonzero(ds["valid"].values & ds["done"].values)
    key = _sep_key(ds) if by == "separation_speed_rpm" else ds[by].values.astype(float)
    better = RESPONSES[by][1] or 1
    k = -better * key[ok]
    k = np.where(np.isnan(k), np.inf, k)
    tie = ds["max_seating_velocity_m_s"].values[ok]
    tie = np.where(np.isnan(tie), np.inf, tie)
    return ok[np.lexsort((tie, k))]


def _fmt_val(v) -> str:
    if isinstance(v, (float, np.floating)):
        return f"{v:.4g}"
    return str(v)


def ranked_table(ds, by: str = "separation_speed_rpm", top: int = 10) -> str:
    """The ranked table (text): rank, design, factor values, the main responses."""
    order = rank(ds, by)
    names = factor_names(ds)
    top_sp = float(ds["speed_rpm"].values.max()) if ds.sizes["speed_rpm"] else math.nan
    cols = [("rank", ""), ("design", "")] + [(n, ds[n].attrs.get("units", "")) for n in names] + \
        [_SHORT[r] for r in MAIN]
    rows = []
    base_rank = None
    is_base = ds["is_base"].values
    for r, i in enumerate(order):
        if is_base[i]:
            base_rank = r + 1
        if r >= top and not is_base[i]:
            continue
        row = [str(r + 1), str(int(i)) + (" (base)" if is_base[i] else "")]
        row += [_fmt_val(ds[n].values[i]) for n in names]
        for resp in MAIN:
            v = float(ds[resp].values[i])
            if resp == "separation_speed_rpm" and not ds["separation_found"].values[i] > 0.5:
                row.append(f">{top_sp:.0f}")
            else:
                row.append("nan" if not math.isfinite(v) else f"{v:.4g}")
        rows.append(row)
    w = [max(len(c[0]), len(c[1]), *(len(r[j]) for r in rows)) if rows else max(len(c[0]), len(c[1]))
         for j, c in enumerate(cols)]
    lines = [" ".join(c[0].rjust(w[j]) for j, c in enumerate(cols)),
             " ".join(c[1].rjust(w[j]) for j, c in enumerate(cols))]
    lines += [" ".join(x.rjust(w[j]) for j, x in enumerate(r)) for r in rows]
    n_valid = len(order)
    n_done = int(ds["done"].values.sum())
    better = "higher" if (RESPONSES[by][1] or 1) > 0 else "lower"
    head = (f"{n_done} of {ds.sizes['design']} designs run, {n_valid} valid; ranked by {by} ({better} is better"
            f"{', not floating in the study speeds first' if by == 'separation_speed_rpm' else ''}), then the lower "
            f"max seating velocity; top {min(top, n_valid)}" + (f", base design rank {base_rank}" if base_rank else ""))
    return "\n".join([head] + lines)


def invalid_summary(ds, limit: int = 5) -> str:
    bad = np.flatnonzero(ds["done"].values & ~ds["valid"].values)
    if not bad.size:
        return ""
    reasons = ds["reason"].values
    lines = [f"{bad.size} invalid design(s):"]
    for i in bad[:limit]:
        lines.append(f"  design {int(i)}: {reasons[i]}")
    if bad.size > limit:
        lines.append(f"  ... ({bad.size - limit} more: the `reason` variable of the store)")
    return "\n".join(lines)


def write_csv(ds, path: str | Path) -> None:
    """One row per design: design, is_base, valid, reason, factors, the per-design responses (units in the header)."""
    names = factor_names(ds)
    hdr = ["design", "is_base", "done", "valid", "reason"]
    hdr += [f"{n} [{ds[n].attrs.get('units')}]" if ds[n].attrs.get("units") else n for n in names]
    hdr += [f"{r} [{RESPONSES[r][0]}]" for r in RESPONSES]
    cols = {n: ds[n].values for n in names}
    resp = {r: ds[r].values for r in RESPONSES}
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(hdr)
            for i in range(ds.sizes["design"]):
                row = [i, int(ds["is_base"].values[i]), int(ds["done"].values[i]), int(ds["valid"].values[i]),
                       str(ds["reason"].values[i])]
                row += [repr(float(cols[n][i])) if cols[n].dtype.kind in "fiu" else str(cols[n][i]) for n in names]
                row += ["" if not math.isfinite(float(resp[r][i])) else repr(float(resp[r][i])) for r in RESPONSES]
                w.writerow(row)
    except OSError as exc:
        raise InputError(f"--csv {str(path)!r}: cannot write the file ({exc.strerror or exc})",
                         "choose a writable path") from None


def percentile_1(ds) -> tuple[float, int, int]:
    """1st percentile of the separation speed over the valid designs [rpm] (a design that does not float
    in the study's speeds counts as above the highest one), with the number of valid and of censored designs."""
    ok = ds["valid"].values & ds["done"].values
    key = _sep_key(ds)[ok]
    if not key.size:
        return math.nan, 0, 0
    p = float(np.percentile(key, 1.0, method="inverted_cdf"))
    return p, int(key.size), int(np.isinf(key).sum())


def plot_main_effects(ds):
    """Main effects: per response (rows) and factor (columns) the mean response per level (numbers:
    up to 5 equal-count bins), valid designs only. Returns the matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = factor_names(ds)
    resp = [r for r in MAIN if r != "max_lift_mm"]
    ok = ds["valid"].values & ds["done"].values
    fig, axes = plt.subplots(len(resp), len(names), figsize=(2.6 * len(names) + 1, 1.7 * len(resp) + 1),
                             squeeze=False, sharey="row")
    for j, n in enumerate(names):
        x = ds[n].values[ok]
        for i, r in enumerate(resp):
            ax = axes[i][j]
            y = ds[r].values[ok].astype(float)
            if r == "separation_speed_rpm":
                y = np.where(ds["separation_found"].values[ok] > 0.5, y, np.nan)
            if x.dtype.kind in "fiu":
                xs = x.astype(float)
                uniq = np.unique(xs[np.isfinite(xs)])
                if len(uniq) <= 6:
                    lv = uniq
                    means = [np.nanmean(y[xs == u]) if np.isfinite(y[xs == u]).any() else np.nan for u in uniq]
                else:
                    edges = np.quantile(xs, np.linspace(0, 1, 6))
                    b = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, 4)
                    lv = [xs[b == k].mean() for k in range(5) if (b == k).any()]
                    means = [np.nanmean(y[b == k]) if np.isfinite(y[b == k]).any() else np.nan
                             for k in range(5) if (b == k).any()]
                ax.plot(lv, means, "o-")
            else:
                xs = np.array([str(v) for v in x], dtype=object)
                lv = list(dict.fromkeys(xs))
                means = [np.nanmean(y[xs == u]) if np.isfinite(y[xs == u]).any() else np.nan for u in lv]
                ax.plot(range(len(lv)), means, "o-")
                ax.set_xticks(range(len(lv)))
                ax.set_xticklabels(lv, rotation=30, fontsize=7, ha="right")
            if i == len(resp) - 1:
                u = ds[n].attrs.get("units")
                ax.set_xlabel(f"{n}" + (f" [{u}]" if u else ""), fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{_SHORT[r][0]} [{_SHORT[r][1]}]", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle(f"{ds.attrs.get('study_name')}: main effects (mean per level, {int(ok.sum())} valid designs, "
                 f"model {ds.attrs.get('model')})", fontsize=9)
    fig.tight_layout()
    return fig


def plot_separation_distribution(ds):
    """Histogram of the separation speed (Monte Carlo) with its 1st percentile; the Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p1, n, cens = percentile_1(ds)
    ok = ds["valid"].values & ds["done"].values & (ds["separation_found"].values > 0.5)
    sep = ds["separation_speed_rpm"].values[ok]
    fig, ax = plt.subplots(figsize=(7, 4))
    if sep.size:
        ax.hist(sep, bins=min(30, max(5, sep.size // 5)), color="C0", alpha=0.8)
    if math.isfinite(p1):
        ax.axvline(p1, color="r", ls="--", label=f"1st percentile {p1:.0f} rpm")
    over = ds.attrs.get("overspeed_rpm")
    if over and math.isfinite(over):
        ax.axvline(over, color="k", ls=":", label=f"overspeed {over:g} rpm")
    ax.set_xlabel("dynamic separation speed [rpm]")
    ax.set_ylabel("designs")
    ax.legend(fontsize=8)
    ax.set_title(f"{ds.attrs.get('study_name')}: {n} valid designs, {cens} without float up to "
                 f"{float(ds['speed_rpm'].values.max()):.0f} rpm (model {ds.attrs.get('model')})", fontsize=9)
    fig.tight_layout()
    return fig


def plot_scatter_matrix(ds, responses=("separation_speed_rpm", "max_seating_velocity_m_s",
                                       "min_contact_force_overspeed_n", "lift_area_mm_crank_deg")):
    """Scatter matrix of the numeric factors and a few responses over the valid designs (histograms on
    the diagonal); a categorical factor colours the points. Returns the Figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = ds["valid"].values & ds["done"].values
    names = factor_names(ds)
    num = [n for n in names if ds[n].values.dtype.kind in "fiu"]
    cat = next((n for n in names if n not in num), None)
    cols = num + [r for r in responses if r in ds]
    data = {c: ds[c].values[ok].astype(float) for c in cols}
    if "separation_speed_rpm" in data:
        data["separation_speed_rpm"] = np.where(ds["separation_found"].values[ok] > 0.5,
                                                data["separation_speed_rpm"], np.nan)
    if cat is not None:
        labels = np.array([str(v) for v in ds[cat].values[ok]], dtype=object)
        levels = list(dict.fromkeys(labels))
        colors = np.array([levels.index(v) for v in labels])
    else:
        levels, colors = [], np.zeros(int(ok.sum()))
    k = len(cols)
    fig, axes = plt.subplots(k, k, figsize=(1.9 * k + 1, 1.9 * k + 1), squeeze=False)
    for i, ci in enumerate(cols):
        for j, cj in enumerate(cols):
            ax = axes[i][j]
            if i == j:
                x = data[ci][np.isfinite(data[ci])]
                if x.size:
                    ax.hist(x, bins=15, color="0.6")
            else:
                ax.scatter(data[cj], data[ci], c=colors, s=6, cmap="tab10", vmin=0, vmax=9)
            if i == k - 1:
                ax.set_xlabel(_SHORT.get(cj, (cj,))[0], fontsize=7)
            if j == 0:
                ax.set_ylabel(_SHORT.get(ci, (ci,))[0], fontsize=7)
            ax.tick_params(labelsize=6)
    if levels:
        import matplotlib.lines as mlines

        handles = [mlines.Line2D([], [], marker="o", ls="", color=plt.cm.tab10(n), label=lv)
                   for n, lv in enumerate(levels[:10])]
        fig.legend(handles=handles, title=cat, fontsize=7, title_fontsize=7, loc="upper right")
    fig.suptitle(f"{ds.attrs.get('study_name')}: scatter matrix ({int(ok.sum())} valid designs)", fontsize=9)
    fig.tight_layout()
    return fig
