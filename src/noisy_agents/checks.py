"""What every value that enters the package is checked against, in one place: a bool is not an
integer (``isinstance(True, int)`` is true in Python), a float is not an integer even where its
fraction is 0, and a number is finite. CLI flags, ``--env-option``, ``--reward-option``, sweep
files and ``config.json`` all go through these."""

from __future__ import annotations

import math
from typing import Any


def is_integer(value: Any) -> bool:
    """An ``int`` and not a ``bool``."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A finite ``int`` or ``float``, not a ``bool``."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def fits_type(value: Any, default: Any) -> bool:
    """Whether ``value`` may replace ``default``: the same type, bools only for bools, an
    integer where a float is expected, and a list or tuple for a tuple (JSON has only lists)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, float):
        return is_number(value)
    if isinstance(default, tuple | list):
        return isinstance(value, tuple | list)
    return isinstance(value, type(default))


def type_name(default: Any) -> str:
    """How the type of the values that may replace ``default`` reads in an error line."""
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, tuple | list):
        return "a list"
    return {int: "an integer", float: "a number", str: "a string"}.get(
        type(default), type(default).__name__
    )
