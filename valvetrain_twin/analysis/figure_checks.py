"""Checks that a matplotlib figure reads without a legend hunt (used by the tests of every plot).

:func:`figure_problems` lists, for a drawn figure:

* axes (with data) without an x or y label — a twin axis (``twinx``) must have its own y label;
* data lines / bar groups without a legend entry (their label is in no legend of the figure);
  reference lines drawn with ``gid="reference"`` (the zero line, a grid-like guide) are exempt;
* text (axes text and figure text, not titles/labels/legends) whose box covers a point of a data
  line, in display coordinates after drawing.
"""

from __future__ import annotations

import numpy as np

REFERENCE = "reference"


def _legend_labels(fig) -> set[str]:
    labels: set[str] = set()
    legends = list(fig.legends)
    for ax in fig.axes:
        if ax.get_legend() is not None:
            legends.append(ax.get_legend())
    for lg in legends:
        labels |= {t.get_text() for t in lg.get_texts()}
    return labels


def _data_lines(ax):
    for ln in ax.get_lines():
        if ln.get_gid() == REFERENCE or not ln.get_visible():
            continue
        yield ln


def _line_points(ln, n_per_segment: int = 20) -> np.ndarray:
    """Display coordinates of a line, segments filled in (an axvline has only its two ends)."""
    xy = np.column_stack([np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)])
    xy = ln.get_transform().transform(xy)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if xy.shape[0] < 2:
        return xy
    s = np.linspace(0.0, 1.0, n_per_segment, endpoint=False)
    seg = xy[:-1, None, :] + (xy[1:, None, :] - xy[:-1, None, :]) * s[None, :, None]
    return np.vstack([seg.reshape(-1, 2), xy[-1:]])


def figure_problems(fig) -> list[str]:
    """Problems of ``fig`` (see module docstring); empty when it reads."""
    fig.canvas.draw()
    out: list[str] = []
    labels = _legend_labels(fig)
    renderer = fig.canvas.get_renderer()
    for i, ax in enumerate(fig.axes):
        if not ax.get_visible() or ax.get_label() == "<colorbar>":
            continue
        has_data = bool(ax.get_lines() or ax.patches or ax.collections)
        twin = any(o is not ax and o.bbox.bounds == ax.bbox.bounds for o in fig.axes)
        if has_data and not ax.get_ylabel():
            out.append(f"axes {i}: no y label")
        shares_x = ax.get_shared_x_axes().get_siblings(ax)
        if has_data and not ax.get_xlabel() and not any(o.get_xlabel() for o in shares_x) and not twin:
            out.append(f"axes {i}: no x label")
        for ln in _data_lines(ax):
            lab = ln.get_label()
            if lab.startswith("_") or lab not in labels:
                out.append(f"axes {i} ({ax.get_ylabel()}): line {lab!r} has no legend entry")
        for c in ax.containers:
            lab = c.get_label()
            if lab is None or lab.startswith("_") or lab not in labels:
                out.append(f"axes {i} ({ax.get_ylabel()}): bars {lab!r} have no legend entry")
    texts = [t for ax in fig.axes for t in ax.texts] + list(fig.texts)
    pts = [(ax, _line_points(ln)) for ax in fig.axes for ln in _data_lines(ax)]
    for t in texts:
        if not t.get_visible() or not t.get_text().strip():
            continue
        bb = t.get_window_extent(renderer)
        for ax, p in pts:
            if p.size == 0:
                continue
            inside = ((p[:, 0] >= bb.x0) & (p[:, 0] <= bb.x1) & (p[:, 1] >= bb.y0) & (p[:, 1] <= bb.y1))
            clip = ax.bbox  # points outside the axes are not drawn
            inside &= (p[:, 0] >= clip.x0) & (p[:, 0] <= clip.x1) & (p[:, 1] >= clip.y0) & (p[:, 1] <= clip.y1)
            if inside.any():
                out.append(f"text {t.get_text()[:40]!r} covers a line of axes {ax.get_ylabel()!r}")
                break
    return out
