"""Exception types of valvetrain_twin.

Every error a user can cause is a :class:`TwinError`: its message names the fault (file, YAML path,
parameter, value) and its ``hint`` says what to do. The CLI prints ``str(err)`` on one line and
exits non-zero; nodes log it and keep running. No bare tracebacks reach a user.
"""

from __future__ import annotations


class TwinError(Exception):
    """Base of all user-facing errors.

    Parameters
    ----------
    message:
        What is wrong, naming the offending item and value.
    hint:
        What to do about it (optional).
    """

    exit_code = 2

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        if self.hint:
            return f"{self.message} ({self.hint})"
        return self.message


class ConfigError(TwinError):
    """A configuration file or value is missing, malformed or out of its physical range.

    ``path`` is the dotted YAML path of the offending value (e.g. ``valvetrains.exhaust.valve.mass_kg``)
    when one is known.
    """

    def __init__(self, message: str, hint: str | None = None, path: str | None = None):
        super().__init__(message, hint)
        self.path = path


class LawError(TwinError):
    """Unknown cam law, or law parameters out of range (h <= 0, beta <= 0, ...)."""


class CompositionError(LawError):
    """A law composed of acceleration segments does not join continuously or does not close.

    ``joint`` is the index of the joint (between segment ``joint-1`` and ``joint``, or ``None`` for
    the closure check), ``quantity`` the discontinuous quantity, ``jump`` the size of the jump in SI.
    """

    def __init__(self, message: str, hint: str | None = None, joint: int | None = None,
                 quantity: str | None = None, jump: float | None = None):
        super().__init__(message, hint)
        self.joint = joint
        self.quantity = quantity
        self.jump = jump


class InputError(TwinError):
    """Bad input data: a CSV table, a crank-angle message, a command-line value."""


class BagError(TwinError):
    """A bag cannot be read, is truncated, foreign, or lacks a needed topic."""


class SimulationError(TwinError):
    """The dynamics could not be advanced (non-finite state, invalid model change)."""


class BenchDataError(InputError):
    """A bench measurement file or its channel mapping cannot be used (``valvetrain-twin import``):
    a missing channel, an unknown unit, an angle that goes back, a truncated file. ``channel`` names
    the file's channel (or the mapping key) at fault when one is known."""

    def __init__(self, message: str, hint: str | None = None, channel: str | None = None):
        super().__init__(message, hint)
        self.channel = channel
