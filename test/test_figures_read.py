"""The figures read without a legend hunt: labelled axes on both sides, a legend entry for every line,
units not mixed on one axis, rated/overspeed marked, no text over the curves (issue 13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin.analysis.figure_checks import figure_problems

ROOT = Path(__file__).resolve().parents[1]


def test_checker_finds_what_a_person_would():
    """The checker itself: an unlabelled line, a missing y label and text over a curve are found."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    x = np.linspace(0, 1, 50)
    ax.plot(x, x, label="a")
    ax.plot(x, 1 - x)  # no label
    ax.legend()
    ax.set_xlabel("x [1]")
    ax.text(0.5, 0.5, "over the crossing", transform=ax.transAxes)
    p = figure_problems(fig)
    assert any("no y label" in q for q in p)
    assert any("no legend entry" in q for q in p)
    assert any("covers a line" in q for q in p)
    plt.close(fig)


def test_sweep_figure_reads():
    from valvetrain_twin.commands.sweep import sweep_figure

    rpm = [1500.0, 1900.0, 2300.0, 2700.0]
    res = {"rpm": rpm, "dynamic_separation_speed_rpm": 2700.0, "qs_separation_speed_rpm": 2650.0,
           "results": [{"peak_acceleration_m_s2": 2000 + r, "min_contact_force_n": 2700 - r, "float_total_cam_deg": 0.0,
                        "seating_velocity_m_s": 0.2, "bounces_per_cycle": 0.0, "surge_amplitude_n": 3.0,
                        "peak_drive_torque_n_m": 30.0} for r in rpm]}
    fig = sweep_figure(res, "test", rated_rpm=2100.0, overspeed_rpm=2300.0)
    assert figure_problems(fig) == []
    ylabels = [a.get_ylabel() for a in fig.axes]
    assert "float [cam deg / cycle]" in ylabels and "bounces per cycle [1]" in ylabels  # both sides labelled
    for lab in ylabels:  # one unit per axis
        assert lab.count("[") == 1, lab
    legend = {t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts()}
    assert "rated 2100 rpm" in legend and "overspeed 2300 rpm" in legend
    assert any(t.startswith("separation (dynamic)") for t in legend)
    assert any(t.startswith("separation (quasi-static)") for t in legend)


@pytest.mark.parametrize("no,law", [(8, "cycloidal"), (12, "modified-trapezoidal")])
def test_dynamic_figures_read_like_figs_5_to_7(no, law):
    from valvetrain_twin.analysis.cam_figures import paper_figure  # noqa: F401 - the style reference
    from valvetrain_twin.analysis.dyn_figures import dynamic_figure, figure_config

    fig = dynamic_figure(*figure_config(None), no, law, 2100.0)
    assert figure_problems(fig) == []  # the parameter text is under the axes, not on the curves
    ax = fig.axes[0]
    assert ax.get_title().startswith(f"Fig. {no} — ")  # as "Fig. 5 — ..." of Figs 5-7
    assert [t.get_text() for t in ax.get_xticklabels()][:3] == ["0", "π/8", "π/4"]  # ticks every π/8 as Figs 5-7
    assert ax.get_legend().get_title().get_text() == "max. cam lift"


def test_analysis_figures_read():
    from valvetrain_twin.analysis.bag_analysis import analyze_bag
    from valvetrain_twin.analysis.report import N_DRAWN, cycles_figure, harmonics_figure

    a = analyze_bag(ROOT / "bags" / "sample_demo")
    fig = cycles_figure(a)
    assert figure_problems(fig) == []
    ax = fig.axes[0]
    n_cycles = [ln for ln in ax.get_lines() if ln.get_label().startswith("cycle ")]
    assert 1 <= len(n_cycles) <= N_DRAWN  # a few labelled cycles, not hundreds
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "kinematic lift (cam law)" in labels and "median cycle" in labels
    fig = harmonics_figure(a)
    assert figure_problems(fig) == []
    labels = [t.get_text() for x in fig.axes if x.get_legend() for t in x.get_legend().get_texts()]
    assert any("f_surge" in t for t in labels)  # the surge line the resonance events are about
