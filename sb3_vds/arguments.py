"""argparse types shared by sb3_vds's command lines (``sb3_vds.train``, ``sb3_vds.plot``) and the benchmarks."""

from __future__ import annotations

import argparse
from typing import NoReturn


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


def non_negative_int(text: str) -> int:
    """An integer of at least 0, or argparse's error naming the value."""
    return _int_at_least(text, 0, "0 or more")


class CommandLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line and exit status 2, as the commands' other errors."""

    def error(self, message: str) -> NoReturn:
        """Print ``message`` on one line (no usage block) and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")
