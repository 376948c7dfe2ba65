"""Stopping a run on SIGINT (Ctrl-C) or SIGTERM (a scheduler's preemption) without losing its work.

The first signal asks the run to stop: it finishes the rollout in progress (at most one training cycle: SB3 stores
a step's transitions, and trains on them, only at the rollout's end), writes a checkpoint at the next rollout
start, where every checkpoint is written, and exits with 130 (SIGINT) or 143 (SIGTERM) and one line saying how
to resume. A second signal aborts at once (the last complete checkpoint stays). The processes a run starts
(subprocess envs, the ensemble's worker) ignore both: the run that owns them stops them.
"""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType
from typing import Any, TypeVar

_Stop = TypeVar("_Stop", bound="StopOnSignals")

#: The signals a run stops on.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: What a run writes to stderr on the first signal: a process that started it (``benchmarks.run_grid``) reads it in
#: the run's log to know the run received the signal itself, and must not send it again (a second one aborts).
STOPPING_WORDS = "stopping after the rollout in progress"


class RunStopped(Exception):
    """A run stopped by a signal after writing its checkpoint; the message says how to resume it.

    :param signum: the signal
    :param message: the one line to print
    """

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """The shell's code for a process ended by the signal: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


class StopOnSignals:
    """Within its ``with`` block, SIGINT and SIGTERM set :attr:`received` instead of ending the process; a second
    one aborts at once (``os._exit(128 + signal)``). Outside the main thread it installs nothing."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def requested(self) -> bool:
        """Whether a stop was asked for."""
        return self.received is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            say(f"{name} again: aborting now; --resume continues from the last complete checkpoint.")
            os._exit(128 + signum)
        self.received = signum
        say(f"{name}: {STOPPING_WORDS}, with a checkpoint (a second signal aborts at once).")

    def __enter__(self: _Stop) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()


def ignore_stop_signals() -> None:
    """In a process a run starts (a subprocess env, the ensemble's worker): leave SIGINT and SIGTERM to the run,
    which stops the process itself (a Ctrl-C reaches every process of the terminal's group)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def say(line: str) -> None:
    """Write ``line`` to stderr, safely from a signal handler."""
    # os.write, not print: a signal handler may run while print holds the stream's lock.
    os.write(2, f"{line}\n".encode())
