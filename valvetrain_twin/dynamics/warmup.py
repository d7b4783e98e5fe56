"""The numba kernels ahead of the nodes: compiling them once, and where numba caches them (ROS-free).

The kernels of :mod:`.integrator` are ``@njit(cache=True)``: compiled on first use (~15 s for one
process on an idle 2-core machine, minutes when several processes compile at once on a busy one)
and written to numba's on-disk cache, from which a later process loads them in well under a second.
Where the cache is (and the per-user directory of a read-only package): :mod:`.cachedir`, whose
functions are re-exported here.

:func:`warm_up` runs a :class:`~valvetrain_twin.dynamics.Stepper` of each model for a few steps, so
that the kernels are compiled (or loaded) in this process before the nodes need them; ``valvetrain-twin
demo`` calls it before it starts any node.
"""

from __future__ import annotations

import os
import time

from .cachedir import PACKAGE_DIR, ensure_cache_dir, user_cache_dir  # noqa: F401 - re-exported

#: kernels called from Python by the Stepper (the others are compiled into these)
ENTRY_KERNELS = ("run_pieces", "build_tables", "hermite_maps_into")


def _dispatchers() -> dict:
    """name -> numba dispatcher of every kernel of the integrator."""
    from numba.core.registry import CPUDispatcher

    from . import integrator

    return {k: v for k, v in vars(integrator).items() if isinstance(v, CPUDispatcher)}


def cache_dir() -> str:
    """The directory numba caches the integrator's kernels in."""
    d = _dispatchers()["run_pieces"]
    return str(d.stats.cache_path)


def kernels_cached() -> bool:
    """True when the on-disk cache has an index for every entry kernel (the next load is likely a hit;
    a changed source makes numba recompile anyway)."""
    try:
        ds = _dispatchers()
        return all(os.path.exists(ds[k]._cache._cache_file._index_path) for k in ENTRY_KERNELS)
    except Exception:  # noqa: BLE001 - numba internals: treat as not cached
        return False


def _cache_counts() -> tuple[int, int]:
    hits = misses = 0
    for d in _dispatchers().values():
        st = d.stats
        hits += sum(st.cache_hits.values())
        misses += sum(st.cache_misses.values())
    return hits, misses


def warm_up(models=("1dof",), valvetrain=None, config=None, overrides=(), valve: str = "exhaust",
            spacing_deg: float = 0.5) -> dict:
    """Compile (or load from numba's cache) the kernels of a Stepper of each model in ``models``.

    Each Stepper is reset and advanced over a few steps at 100 rad/s, as sim_node's own warm-up.
    ``valvetrain``: a :class:`~valvetrain_twin.dynamics.Valvetrain`; else loaded from ``config`` /
    ``overrides`` (None: the shipped config), valve ``valve``.

    Returns ``{"seconds", "models", "compiled", "loaded", "cache_dir"}``: wall time, the models run,
    kernels compiled in this call (numba cache misses) and loaded from the cache (cache hits).
    """
    t0 = time.perf_counter()
    from .params import load_valvetrain
    from .stepper import Stepper

    if valvetrain is None:
        from ..config import load_config

        data, _ = load_config(config, list(overrides or ()))
        valvetrain = load_valvetrain(data, valve=valve)
    h0, m0 = _cache_counts()
    done = []
    for model in dict.fromkeys(models):   # unique, in order
        s = Stepper(valvetrain, model=model, spacing_deg=spacing_deg)
        w = 100.0
        s.reset(cam_angle=0.0, cam_speed=w, time=0.0)
        for k in range(1, 4):
            s.advance(cam_angle=k * 0.02, cam_speed=w, time=k * 0.02 / w)
        done.append(model)
    h1, m1 = _cache_counts()
    return {"seconds": time.perf_counter() - t0, "models": done, "compiled": m1 - m0, "loaded": h1 - h0,
            "cache_dir": cache_dir()}
