"""Deprecated public names of sb3_vds 0.4, kept working (with a ``DeprecationWarning``) until 0.6."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

#: Old name -> ``(module, new name)`` of every deprecated alias.
RENAMED: dict[str, tuple[str, str]] = {
    "GoalSampler": ("sb3_vds.selectors", "GoalSelector"),
    "UniformGoalSampler": ("sb3_vds.selectors", "UniformGoalSelector"),
    "ValueDisagreementSampler": ("sb3_vds.selectors", "ValueDisagreementSelector"),
    "PAPER_VDS_KWARGS": ("sb3_vds.presets", "PAPER_ENSEMBLE_KWARGS"),
}


def module_getattr(module_name: str, names: tuple[str, ...]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that resolves the deprecated ``names`` to their new objects, with a warning.

    :param module_name: the module that defines it (for the ``AttributeError`` of other names)
    :param names: the old names this module still offers
    :return: the ``__getattr__`` function
    """

    def __getattr__(name: str) -> Any:
        if name in names:
            new_module, new_name = RENAMED[name]
            warnings.warn(
                f"sb3_vds: {name} is deprecated and will be removed in 0.6: use {new_module}.{new_name}.",
                DeprecationWarning,
                stacklevel=2,
            )
            return getattr(importlib.import_module(new_module), new_name)
        raise AttributeError(f"module {module_name!r} has no attribute {name!r}")

    return __getattr__
