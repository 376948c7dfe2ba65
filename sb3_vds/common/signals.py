"""The signals a run stops on, in one place: the run's handlers (:mod:`sb3_vds.tools.stopping`) take them, and the
processes a run starts (subprocess envs, the ensemble's worker) ignore them."""

from __future__ import annotations

import signal

#: The signals a run stops on, the second of which aborts it.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: A request to stop that never aborts the run (None where the OS has no SIGUSR1).
STOP_REQUEST_SIGNAL: signal.Signals | None = getattr(signal, "SIGUSR1", None)
#: Every signal a run's handlers take, and its helper processes ignore.
HANDLED_SIGNALS = (*STOP_SIGNALS, *([STOP_REQUEST_SIGNAL] if STOP_REQUEST_SIGNAL is not None else []))


def ignore_stop_signals() -> None:
    """In a process a run starts (a subprocess env, the ensemble's worker): leave SIGINT, SIGTERM and SIGUSR1 to the
    run, which stops the process itself (a Ctrl-C reaches every process of the terminal's group)."""
    for signum in HANDLED_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
