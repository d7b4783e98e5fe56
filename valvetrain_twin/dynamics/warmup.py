"""The numba kernels ahead of the nodes: where numba caches them, and compiling them once (ROS-free).

The kernels of :mod:`.integrator` are ``@njit(cache=True)``: compiled on first use (~15 s for one
process on an idle 2-core machine, minutes when several processes compile at once on a busy one)
and written to numba's on-disk cache, from which a later process loads them in well under a second.

Where numba 0.68 caches: ``$NUMBA_CACHE_DIR`` when set; else next to the source
(``dynamics/__pycache__``) when that is writable; else a user-wide directory (``~/.cache/numba``);
and when none of these is writable, importing the integrator fails (``RuntimeError: cannot cache
function ...: no locator available``). :func:`ensure_cache_dir` runs before integrator.py imports
numba: when the user has not set ``NUMBA_CACHE_DIR`` and the package directory is not writable (an
installed, read-only package: a colcon install into a read-only prefix, a site-packages owned by
root), it sets ``NUMBA_CACHE_DIR`` to a per-user directory of the twin
(``$XDG_CACHE_HOME/valvetrain_twin/numba`` or ``~/.cache/valvetrain_twin/numba``; when that is not
writable either, ``<tmp>/valvetrain_twin-<uid>/numba``), inherited by the processes it starts.

:func:`warm_up` runs a :class:`~valvetrain_twin.dynamics.Stepper` of each model for a few steps, so
that the kernels are compiled (or loaded) in this process before the nodes need them; ``valvetrain-twin
demo`` calls it before it starts any node.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

#: the directory numba caches next to (integrator.py's)
PACKAGE_DIR = Path(__file__).resolve().parent
#: kernels called from Python by the Stepper (the others are compiled into these)
ENTRY_KERNELS = ("run_block", "build_tables", "hermite_maps_into")


def _writable_dir(path: Path) -> bool:
    """True when ``path`` exists or can be made and a file can be created in it (numba's own test)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def user_cache_dir(environ=None) -> Path:
    """The twin's per-user numba cache: ``$XDG_CACHE_HOME/valvetrain_twin/numba`` (or ``~/.cache/...``)."""
    env = os.environ if environ is None else environ
    home = env.get("HOME") or os.path.expanduser("~")
    base = env.get("XDG_CACHE_HOME") or os.path.join(home, ".cache")
    return Path(base) / "valvetrain_twin" / "numba"


def _tmp_cache_dir() -> Path | None:
    """``<tmp>/valvetrain_twin-<uid>/numba``, only in a directory of this user's (mode 0700)."""
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    top = Path(tempfile.gettempdir()) / f"valvetrain_twin-{uid}"
    try:
        top.mkdir(mode=0o700, exist_ok=True)
        st = top.lstat()
        if hasattr(os, "getuid") and (st.st_uid != os.getuid() or not top.is_dir() or top.is_symlink()):
            return None
    except OSError:
        return None
    return top / "numba"


def ensure_cache_dir(environ=None) -> str | None:
    """Choose ``NUMBA_CACHE_DIR`` when numba could not cache next to the package; returns the value set
    (None when nothing was set: the user's own NUMBA_CACHE_DIR, or a writable package directory)."""
    env = os.environ if environ is None else environ
    if env.get("NUMBA_CACHE_DIR"):
        return None
    if _writable_dir(PACKAGE_DIR / "__pycache__"):
        return None
    for cand in (user_cache_dir(env), _tmp_cache_dir()):
        if cand is not None and _writable_dir(cand):
            env["NUMBA_CACHE_DIR"] = str(cand)
            cfg = sys.modules.get("numba.core.config")
            if cfg is not None and env is os.environ:  # numba already imported: its config too
                setattr(cfg, "CACHE_DIR", str(cand))
            return str(cand)
    return None  # nothing writable: numba's own fallbacks decide (and name the problem)


def _dispatchers() -> dict:
    """name -> numba dispatcher of every kernel of the integrator."""
    from numba.core.registry import CPUDispatcher

    from . import integrator

    return {k: v for k, v in vars(integrator).items() if isinstance(v, CPUDispatcher)}


def cache_dir() -> str:
    """The directory numba caches the integrator's kernels in."""
    d = _dispatchers()["run_block"]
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
