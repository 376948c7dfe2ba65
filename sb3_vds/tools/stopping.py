"""Stopping a run on SIGINT (Ctrl-C), SIGTERM (a scheduler's preemption) or SIGUSR1 (a supervisor's request)
without losing its work.

The first signal asks the run to stop: it finishes the rollout in progress (at most one training cycle: SB3 stores
a step's transitions, and trains on them, only at the rollout's end), writes a checkpoint at the next rollout
start, where every checkpoint is written, and exits with 128 + the signal's number (130 for SIGINT, 143 for SIGTERM,
138 for SIGUSR1 on Linux) and one line saying how to resume. A second SIGINT or SIGTERM aborts at once (the last
complete checkpoint stays). SIGUSR1 never aborts, however often and in whatever order with the others it comes: a
batch scheduler's warning before a time limit (Slurm's ``--signal=USR1@120``) or a process that started the run
(``benchmarks.run_grid``) can send it without knowing whether the run was signalled already. The processes a run
starts (subprocess envs, the ensemble's worker) ignore all three (:func:`sb3_vds.common.signals.ignore_stop_signals`):
the run that owns them stops them.
"""

from __future__ import annotations

import os
import signal
import threading
from types import FrameType
from typing import Any, TypeVar

from sb3_vds.common.signals import HANDLED_SIGNALS, STOP_SIGNALS

_Stop = TypeVar("_Stop", bound="StopOnSignals")

#: What a run writes to stderr when a signal first asks it to stop.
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
        """The shell's code for a process ended by the signal: 130 for SIGINT, 143 for SIGTERM (128 + its number)."""
        return 128 + self.signum


class StopOnSignals:
    """Within its ``with`` block, SIGINT, SIGTERM and SIGUSR1 set :attr:`received` (the first of them) instead of
    ending the process; a second SIGINT or SIGTERM aborts at once (``os._exit(128 + signal)``), SIGUSR1 never does.
    Outside the main thread it installs nothing."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._aborts_next = False
        self._previous: dict[int, Any] = {}

    def requested(self) -> bool:
        """Whether a stop was asked for."""
        return self.received is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if signum in STOP_SIGNALS:
            if self._aborts_next:
                say(f"{name} again: aborting now; --resume continues from the last complete checkpoint.")
                os._exit(128 + signum)
            self._aborts_next = True
        if self.received is None:
            self.received = signum
            say(f"{name}: {STOPPING_WORDS}, with a checkpoint (a second SIGINT or SIGTERM aborts at once).")
        elif signum in STOP_SIGNALS:
            say(f"{name}: already {STOPPING_WORDS} (a second SIGINT or SIGTERM aborts at once).")

    def __enter__(self: _Stop) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            for signum in HANDLED_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous.clear()


def say(line: str) -> None:
    """Write ``line`` to stderr, safely from a signal handler."""
    # os.write, not print: a signal handler may run while print holds the stream's lock.
    os.write(2, f"{line}\n".encode())
