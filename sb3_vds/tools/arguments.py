"""argparse types shared by sb3_vds's command lines (``python -m sb3_vds.train``, ``python -m sb3_vds.plot``) and the
benchmarks."""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Sequence
from typing import Any, NoReturn


def _int_at_least(text: str, minimum: int, wording: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {wording}, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be {wording}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer of at least 1, or argparse's error naming the value."""
    return _int_at_least(text, 1, "a positive integer")


def true_or_false(text: str) -> bool:
    """``true`` or ``false`` (as a method label spells a switch), or argparse's error naming the value."""
    if text not in ("true", "false"):
        raise argparse.ArgumentTypeError(f"{text!r} is neither true nor false")
    return text == "true"


def non_negative_int(text: str) -> int:
    """An integer of at least 0, or argparse's error naming the value."""
    return _int_at_least(text, 0, "0 or more")


def feature_switch(value: bool | None, flag: str, modules: tuple[str, ...]) -> bool:
    """Resolve an on/off option that is on by default where the packages it needs are installed.

    :param value: the option's value (None: left out)
    :param flag: the option, e.g. ``"--tensorboard"``
    :param modules: the modules it needs (``sb3_vds[extra]`` installs them)
    :return: whether the option is on
    :raises ImportError: for the option given without its modules, naming how to install them or turn it off
    """
    missing = [module for module in modules if importlib.util.find_spec(module) is None]
    if value and missing:
        raise ImportError(f"{flag} needs {', '.join(missing)}: pip install 'sb3_vds[extra]', or pass --no-{flag[2:]}.")
    return not missing if value is None else value


class DeprecatedAlias(argparse.Action):
    """An option's old name: it sets the new option, and ``namespace.deprecated_names`` records it for a warning.

    The command warns after parsing (argparse's own frames would hide a DeprecationWarning raised here).

    :param option_strings: the old names
    :param dest: the new option's destination
    :param new: the new option, as the warning names it
    :param kwargs: as ``argparse.Action`` takes them
    """

    def __init__(self, option_strings: Sequence[str], dest: str, new: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.new = new

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None
    ) -> None:
        """Set the new option's value and record the old name."""
        setattr(namespace, self.dest, values)
        namespace.deprecated_names = [*getattr(namespace, "deprecated_names", []), (option, self.new)]


class CommandLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line and exit status 2, as the commands' other errors."""

    def error(self, message: str) -> NoReturn:
        """Print ``message`` on one line (no usage block) and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
