"""Checks of the planners' keyword options as Python callers pass them (the CLI's argparse
already types its flags): a bad value is an :class:`~toptray.errors.InvalidInput` that names
it, never a ``TypeError`` from deep inside a solve."""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import InvalidInput


def integer(name: str, value, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (an integral number, not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidInput(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def flag(name: str, value) -> bool:
    """``value`` as a bool (True or False only: a string such as "no" is truthy)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInput(f"{name} must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value, choices: tuple[str, ...]) -> str:
    """``value``, one of ``choices``."""
    if not (isinstance(value, str) and value in choices):
        listed = ", ".join(choices[:-1]) + " or " + choices[-1] if len(choices) > 1 else choices[0]
        raise InvalidInput(f"{name} must be {listed}, got {value!r}")
    return value


def real_in(name: str, value, low: float, high: float, unit: str = "") -> float:
    """``value`` as a finite float in [``low``, ``high``]."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)
    if not (ok and low <= value <= high):
        raise InvalidInput(f"{name} must be in [{low:g}, {high:g}]{' ' + unit if unit else ''}, got {value!r}")
    return float(value)


def time_limit(value) -> float:
    """A time limit [s] as a float: None means none (``inf``); otherwise a number > 0."""
    if value is None:
        return math.inf
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not value > 0:
        raise InvalidInput(f"time limit must be a number of seconds > 0 (or None), got {value!r}")
    return float(value)
