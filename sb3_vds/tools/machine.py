"""Facts about the machine a run trains on, which its wall-clock figures depend on."""

from __future__ import annotations

import platform

import torch as th

from sb3_vds.curricula.vds.ensemble import bfloat16_instructions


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


def cpu_bfloat16() -> str:
    """The CPU's bfloat16 matrix instructions as torch finds them (``amx_tile``, ``avx512_bf16``, joined by ``+``;
    ``none`` without them): a bfloat16 pass's speed depends on them more than on the model name, so the cost and
    precision rows record them."""
    return "+".join(bfloat16_instructions(th.device("cpu"))) or "none"
