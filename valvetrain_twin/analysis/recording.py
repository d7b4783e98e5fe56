"""The front of ``valvetrain-twin analyze``: any recording of the twin, one valve or a whole camshaft.

:func:`analyze_bag` reads the bag once (:func:`~.bag_analysis.load_bag`) and analyses the single valve's
``valvetrain/samples`` (:func:`~.bag_analysis.analyze_data`) or, for a bag of sim_node's camshaft mode
(``camshaft/samples`` and no ``valvetrain/samples``), every lobe (:func:`~.camshaft_analysis.analyze_camshaft`);
:func:`summary_text` is the matching human summary. (Here, not in ``bag_analysis``, so that the camshaft
analysis builds on the single valve's without the two modules importing each other.)
"""

from __future__ import annotations

from pathlib import Path

from .bag_analysis import Analysis, analyze_data, completeness, load_bag
from .bag_analysis import summary_text as _valve_text
from .camshaft_analysis import analyze_camshaft, camshaft_summary_text


def analyze_bag(path: str | Path, monitor_config=None, model_config: str | None = None,
                model_overrides=None, model: str | None = None, published: dict | None = None,
                camshaft_runner=None) -> Analysis:
    """Analyse a bag (see the module docstring; the arguments are
    :func:`valvetrain_twin.analysis.bag_analysis.analyze_bag`'s; ``published``: the publishers' counts
    for the completeness check where known better than the bag's diagnostics, e.g. what the demo heard;
    ``camshaft_runner``: the camshaft re-simulation for ``model_config`` on a camshaft bag,
    :func:`valvetrain_twin.live_camshaft.run_camshaft_on_trace`, given by the caller)."""
    bag = load_bag(path)
    if bag.camshaft is not None:
        if bag.samples.shape[0] == 0:
            return analyze_camshaft(bag, monitor_config, model_config=model_config, published=published,
                                    model_overrides=model_overrides, model=model, model_runner=camshaft_runner)
        bag.warnings.append("the bag holds both valvetrain/samples and camshaft/samples: only the single valve "
                            "(valvetrain/samples) is analysed")
    a = analyze_data(bag, monitor_config, model_config, model_overrides, model)
    if published:
        a.summary["completeness"] = completeness(bag, a.cycles.spacing if a.cycles is not None else None,
                                                 published=published)
    return a


def summary_text(a: Analysis) -> str:
    """The human summary of :func:`analyze_bag`'s result (summary.txt)."""
    return camshaft_summary_text(a) if a.summary.get("mode") == "camshaft" else _valve_text(a)


__all__ = ["analyze_bag", "summary_text"]
