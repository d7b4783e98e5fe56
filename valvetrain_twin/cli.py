"""The ``valvetrain-twin`` command.

Each sub-command lives in ``valvetrain_twin/commands/<name>.py`` and exposes
``register(subparsers) -> argparse.ArgumentParser`` which sets ``func`` (``func(args) -> int``).
Errors a user can cause are :class:`~valvetrain_twin.errors.TwinError` and are printed as one line
``valvetrain-twin: error: ...`` with a non-zero exit; set ``VALVETRAIN_TWIN_DEBUG=1`` for tracebacks.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import __version__
from .errors import TwinError

#: sub-command modules, in help order
COMMANDS = ("profile", "figures", "simulate", "sweep", "float_speed", "demo", "record",
            "analyze", "replay", "export", "bench_import", "compare", "calibrate", "explore", "optimize")
#: sub-command name of a module whose name cannot be it (``import`` is a Python keyword); the others:
#: the module name with ``-`` for ``_`` (float_speed -> float-speed)
COMMAND_NAMES = {"bench_import": "import"}


def command_name(module: str) -> str:
    """The sub-command name that ``commands/<module>.py`` registers."""
    return COMMAND_NAMES.get(module, module.replace("_", "-"))


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like TwinError
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="valvetrain-twin",
                     description="Digital twin of a DMU diesel-engine valvetrain test bench.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as exc:
            if exc.name == f"{__package__}.commands.{name}":
                continue  # command not built yet
            raise
        mod.register(sub)
    return parser


def add_config_args(p: argparse.ArgumentParser, required: bool = False) -> None:
    """``--config FILE`` and repeatable ``--set key=value`` for every command that takes a config."""
    p.add_argument("--config", metavar="FILE", required=required,
                   help="YAML config (default: the shipped config/dmu_engine.yaml)")
    p.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                   help="override any config value, e.g. --set valvetrains.exhaust.valve.mass_kg=0.3 (repeatable; "
                        "every key with its unit and limits: docs/config_schema.md)")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    debug = os.environ.get("VALVETRAIN_TWIN_DEBUG", "") not in ("", "0")
    try:
        return int(args.func(args) or 0)
    except TwinError as exc:
        if debug:
            raise
        print(f"valvetrain-twin: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("valvetrain-twin: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except MemoryError:
        if debug:
            raise
        print(f"valvetrain-twin: error: out of memory running `{' '.join(map(str, argv or sys.argv[1:]))[:200]}` "
              "(ask for less: a coarser --spacing / --rpm-step, a shorter run or bag, fewer --set values; "
              "or free memory)", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - never a bare traceback to the user
        if debug:
            raise
        print(f"valvetrain-twin: internal error: {type(exc).__name__}: {exc} "
              f"(this is a bug; rerun with VALVETRAIN_TWIN_DEBUG=1 for the traceback and report it)",
              file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
