"""Shared helpers of the dynamics commands (simulate, sweep, float-speed)."""

from __future__ import annotations

import json
import math
import sys

from ..errors import InputError


def add_model_args(p, spacing_default: float = 0.5) -> None:
    from ..dynamics.models import model_names

    p.add_argument("--valve", default=None, metavar="NAME",
                   help="valvetrain of the config (valvetrains.<NAME>; default: the only one of the file, "
                        "else exhaust)")
    p.add_argument("--model", default="1dof", choices=model_names(), help="dynamic model (default 1dof)")
    p.add_argument("--spacing-deg", type=float, default=spacing_default, metavar="DEG",
                   help=f"output cam-angle spacing [cam deg] (default {spacing_default})")


def load(args):
    from ..config import load_config
    from ..dynamics import load_valvetrain

    from ._common import pick_valve

    cfg, path = load_config(args.config, args.overrides)
    return load_valvetrain(cfg, pick_valve(cfg, args.valve)), path


def positive(name: str, v) -> float:
    if v is None or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise InputError(f"{name} {v}: must be a finite number > 0")
    return float(v)


def jsonable(x):
    """Replace NaN/inf by None (strict JSON) recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "item"):
        return jsonable(x.item())
    return x


def dump_json(obj) -> None:
    json.dump(jsonable(obj), sys.stdout, indent=1, allow_nan=False)
    sys.stdout.write("\n")


class Progress:
    """A one-line progress bar on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        w = 30
        k = int(w * done / max(total, 1))
        sys.stderr.write(f"\r{self.label} [{'#' * k}{'.' * (w - k)}] {done}/{total}")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
