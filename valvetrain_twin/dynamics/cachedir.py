"""Where numba caches the twin's kernels (ROS-free, imports nothing of the package: the kernel modules
import it before numba).

Where numba 0.68 caches: ``$NUMBA_CACHE_DIR`` when set; else next to the source
(``dynamics/__pycache__``) when that is writable; else a user-wide directory (``~/.cache/numba``);
and when none of these is writable, importing the integrator fails (``RuntimeError: cannot cache
function ...: no locator available``). :func:`ensure_cache_dir` runs before integrator.py (and
camshaft/kernels.py) import numba: when the user has not set ``NUMBA_CACHE_DIR`` and the package
directory is not writable (an installed, read-only package: a colcon install into a read-only prefix, a
site-packages owned by root), it sets ``NUMBA_CACHE_DIR`` to a per-user directory of the twin
(``$XDG_CACHE_HOME/valvetrain_twin/numba`` or ``~/.cache/valvetrain_twin/numba``; when that is not
writable either, ``<tmp>/valvetrain_twin-<uid>/numba``), inherited by the processes it starts.
(:mod:`.warmup` compiles the kernels ahead of the nodes; it was the home of this code, and re-exports it.)
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

#: the directory numba caches next to (integrator.py's)
PACKAGE_DIR = Path(__file__).resolve().parent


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
