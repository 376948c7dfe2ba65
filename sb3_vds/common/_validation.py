"""Checks of user-given settings that fail at once, in one line that names the setting and a valid value."""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np


def check_int(owner: str, name: str, value: Any, minimum: int, example: int) -> int:
    """``value`` as an int, or a ValueError/TypeError naming ``owner``'s option ``name`` and a valid example.

    :param owner: the class or function that takes the option (named in the message)
    :param name: the option's name
    :param value: what was given
    :param minimum: the smallest valid value
    :param example: a valid value, shown in the message
    :return: the value as a Python int
    """
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(
            f"{owner}: {name} must be an integer >= {minimum}, got {value!r} ({type(value).__name__}): "
            f"pass e.g. {name}={example}."
        )
    if value < minimum:
        raise ValueError(f"{owner}: {name} must be at least {minimum}, got {value}: pass e.g. {name}={example}.")
    return int(value)


def check_float(
    owner: str,
    name: str,
    value: Any,
    example: float,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    note: str = "",
) -> float:
    """``value`` as a finite float in the interval, or a ValueError/TypeError naming the option and a valid example.

    :param owner: the class or function that takes the option (named in the message)
    :param name: the option's name
    :param value: what was given
    :param example: a valid value, shown in the message
    :param low: lower end of the valid interval
    :param high: upper end of the valid interval
    :param low_open: exclude ``low``
    :param high_open: exclude ``high``
    :param note: what the option means, added to the message
    :return: the value as a Python float
    """
    opening = "(" if low_open or math.isinf(low) else "["
    closing = ")" if high_open or math.isinf(high) else "]"
    interval = f"{opening}{low:g}, {high:g}{closing}"
    note = f" ({note})" if note else ""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(
            f"{owner}: {name} must be a number in {interval}{note}, got {value!r} ({type(value).__name__}): "
            f"pass e.g. {name}={example:g}."
        )
    number = float(value)
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if not math.isfinite(number) or below or above:
        raise ValueError(
            f"{owner}: {name} must be a finite number in {interval}{note}, got {value!r}: pass e.g. {name}={example:g}."
        )
    return number


def check_bool(owner: str, name: str, value: Any) -> bool:
    """``value`` as a bool, or a TypeError naming the option.

    :param owner: the class or function that takes the option (named in the message)
    :param name: the option's name
    :param value: what was given
    :return: the value as a Python bool
    """
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{owner}: {name} must be True or False, got {value!r} ({type(value).__name__}).")
    return bool(value)


def check_choice(owner: str, name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of ``choices``, else a ValueError naming the option and the choices.

    :param owner: the class or function that takes the option (named in the message)
    :param name: the option's name
    :param value: what was given
    :param choices: the valid values
    :return: the value
    """
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{owner}: {name}={value!r}: use one of {list(choices)}.")
    return value
