"""Helpers shared by the ``valvetrain-twin`` sub-commands: output files checked before a run,
figures saved with one-line errors, the valvetrain picked from a config, and options refused in
a mode where they do not apply."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Iterable, Mapping

from ..errors import InputError


def check_output_file(path, option: str) -> Path:
    """Check *before* a run that ``path`` (given with ``option``, e.g. ``--plot``) can be written.

    The file is opened for appending (so an existing file is left as it is) and removed again when
    it did not exist before. Raises InputError ``--plot 'x/y.png': cannot write the file (...)``.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {str(p)!r}: cannot write the file (it is a folder)", "give a file name")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        raise InputError(f"{option} {str(p)!r}: cannot write the file ({exc.strerror or exc})",
                         "choose a writable path") from None
    if not existed:
        try:
            os.unlink(p)
        except OSError:
            pass
    return p


def save_figure(fig, path, option: str, dpi: int = 110) -> Path:
    """``fig.savefig(path)`` and close the figure; a write failure is an InputError naming ``option``.
    The image is rendered in memory and written with one checked write: matplotlib's own file
    writing reported success on a full disk (``--plot /dev/full``)."""
    import matplotlib.pyplot as plt

    try:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format=Path(path).suffix.lstrip(".").lower() or "png")
        Path(path).write_bytes(buf.getvalue())
    except OSError as exc:
        raise InputError(f"{option} {str(path)!r}: cannot write the file ({exc.strerror or exc})",
                         "choose a writable path") from None
    finally:
        plt.close(fig)
    return Path(path)


#: valvetrain used when --valve is not given and the config defines several
DEFAULT_VALVE = "exhaust"


def pick_valve(cfg: Mapping, requested: str | None, section: str = "valvetrains") -> str:
    """The valvetrain (or event) name to use: ``requested`` (--valve) when given, else the only one of
    ``cfg[section]`` when there is exactly one, else :data:`DEFAULT_VALVE`. A name the config does not
    define raises ConfigError listing the defined names (config.get_named_section)."""
    from ..config import get_named_section

    sec = cfg.get(section) if isinstance(cfg, Mapping) else None
    if not isinstance(sec, Mapping) or not sec:
        return requested or DEFAULT_VALVE  # the loader reports the missing section
    hint = "choose one with --valve NAME"
    if requested is None:
        if len(sec) == 1:
            return str(next(iter(sec)))
        requested = DEFAULT_VALVE
        hint = f"--valve defaults to {DEFAULT_VALVE!r} when the config defines several: {hint}"
    get_named_section(cfg, section, requested, what="valvetrain", hint=hint)
    return requested


def refuse_options(where: str, checks: Iterable[tuple[str, bool, str]]) -> None:
    """Refuse options that do not apply: ``checks`` are (option, given?, what it needs) triples; the
    given ones raise one InputError line, e.g. ``profile --law: --set needs --config/--event``."""
    bad = [f"{opt} {needs}" for opt, given, needs in checks if given]
    if bad:
        raise InputError(f"{where}: {'; '.join(bad)}", "drop the option or use the mode it belongs to")
