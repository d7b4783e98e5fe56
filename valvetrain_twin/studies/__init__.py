"""Design studies (``valvetrain-twin explore``): study files, design generation (full factorial, Latin
hypercube, Sobol, Monte Carlo tolerances), evaluation of one design with the dynamics batch code,
execution on Dask (``dask.distributed``) and the results as an xarray Dataset in a Zarr store.
No ROS. The study file format: docs/studies.md.

    from valvetrain_twin.studies import load_study, generate, run_study, open_store
"""

from __future__ import annotations

from .designs import design_count, generate
from .evaluate import PER_SPEED, RESPONSES, evaluate
from .study import Factor, Study, load_study, parse_study

__all__ = ["PER_SPEED", "RESPONSES", "Factor", "Study", "design_count", "evaluate", "generate", "load_study",
           "parse_study", "run_study", "open_store"]


def run_study(*args, **kwargs):
    """See :func:`valvetrain_twin.studies.runner.run_study` (imports Dask on first use)."""
    from .runner import run_study as _run

    return _run(*args, **kwargs)


def open_store(out):
    """The result Dataset of an explore run (:func:`valvetrain_twin.studies.store.open_store`)."""
    from .store import open_store as _open

    return _open(out)
