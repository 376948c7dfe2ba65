"""Facts about the machine a run trains on, which its wall-clock figures depend on."""

from __future__ import annotations

import platform


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what :func:`platform.processor` says): wall-clock figures
    compare only on one CPU model, so summaries and cost rows record it."""
    try:
        with open("/proc/cpuinfo") as file:
            for line in file:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
