"""Deprecated names and module paths of sb3_vds 0.5, kept working with a ``DeprecationWarning`` until 0.7."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from types import ModuleType
from typing import Any

#: Names that ``sb3_vds`` exported in 0.5 and no longer does -> the module that has them now.
MOVED_NAMES: dict[str, str] = {
    "DISAGREEMENT_FUNCTIONS": "sb3_vds.curricula.vds.curriculum",
    "ENSEMBLE_PRESETS": "sb3_vds.her.presets",
    "PAPER_ENSEMBLE_KWARGS": "sb3_vds.her.presets",
    "BatchedMLP": "sb3_vds.curricula.vds.ensemble",
    "CriticValue": "sb3_vds.curricula.mega.achievability",
    "CurriculumCallback": "sb3_vds.curricula.callback",
    "CutoffSchedule": "sb3_vds.curricula.mega.achievability",
    "DesiredGoalRecord": "sb3_vds.curricula.mega.replay_goals",
    "GaussianKDE": "sb3_vds.curricula.mega.density",
    "GoalSelector": "sb3_vds.curricula.selectors",
    "GoalSource": "sb3_vds.envs.goal_sources",
    "MazeEnv": "sb3_vds.envs",
    "Method": "sb3_vds.tools.naming",
    "QEnsemble": "sb3_vds.curricula.vds.ensemble",
    "ReplayGoalProposer": "sb3_vds.curricula.mega.replay_goals",
    "SeededResets": "sb3_vds.envs.seeded_resets",
    "UniformGoalSelector": "sb3_vds.curricula.selectors",
    "evaluate_success": "sb3_vds.common.evaluation",
    "find_curriculum": "sb3_vds.curricula.wrapper",
    "format_method": "sb3_vds.tools.naming",
    "get_random_state": "sb3_vds.common.random_state",
    "grow_replay_buffer": "sb3_vds.common.buffers",
    "her_original_kwargs": "sb3_vds.her.presets",
    "omega_alpha": "sb3_vds.curricula.mega.density",
    "paper_n_envs": "sb3_vds.her.presets",
    "parse_method": "sb3_vds.tools.naming",
    "register_envs": "sb3_vds.envs",
    "sample_ensemble_batch": "sb3_vds.common.buffers",
    "seed_resets_where_needed": "sb3_vds.envs.seeded_resets",
    "set_random_state": "sb3_vds.common.random_state",
}


def module_getattr(module_name: str) -> Callable[[str], Any]:
    """``sb3_vds``'s module ``__getattr__``: a name of :data:`MOVED_NAMES` from its new module, with a warning.

    :param module_name: the module that defines it (for the ``AttributeError`` of other names)
    :return: the ``__getattr__`` function
    """

    def __getattr__(name: str) -> Any:
        if name in MOVED_NAMES:
            new_module = MOVED_NAMES[name]
            warnings.warn(
                f"sb3_vds.{name} is deprecated (removed in 0.7): import it from {new_module}.",
                DeprecationWarning,
                stacklevel=2,
            )
            return getattr(importlib.import_module(new_module), name)
        raise AttributeError(f"module {module_name!r} has no attribute {name!r}")

    return __getattr__


def moved_module(old: str, new: str) -> ModuleType:
    """The module now at ``new``, for the deprecated path ``old`` (which then names the same module object, so that
    objects pickled under the old path, e.g. a policy class in an SB3 zip, still load); warns once per import.

    :param old: the old module path
    :param new: the new one
    :return: the new module
    """
    warnings.warn(
        f"sb3_vds: the module {old} moved to {new} (the old path is removed in 0.7): import from {new}.",
        DeprecationWarning,
        stacklevel=3,
    )
    return importlib.import_module(new)


def renamed_argument(owner: str, old: str, new: str, old_value: Any, new_value: Any) -> Any:
    """The value of an argument renamed in 0.6, given under its new name or, with a warning, its old one.

    :param owner: the callable, as the message names it (e.g. ``"VecGoalCurriculum"``)
    :param old: the argument's old name
    :param new: its new name
    :param old_value: what was passed under the old name (None: nothing)
    :param new_value: what was passed under the new name (None: nothing)
    :return: the value to use
    """
    if old_value is None:
        return new_value
    if new_value is not None:
        raise TypeError(f"{owner}: pass {new}= alone ({old}= is its deprecated name).")
    warnings.warn(f"{owner}({old}=...) is deprecated (removed in 0.7): pass {new}=...", DeprecationWarning, stacklevel=3)
    return old_value


def renamed_names(module_name: str, renamed: dict[str, str], namespace: dict[str, Any]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for names renamed in 0.6: the old name gives the new object, with a warning.

    :param module_name: the module (its ``__name__``)
    :param renamed: old name -> new name
    :param namespace: the module's ``globals()``
    :return: the ``__getattr__`` function
    """

    def __getattr__(name: str) -> Any:
        if name in renamed:
            warnings.warn(
                f"{module_name}.{name} is deprecated (removed in 0.7): use {renamed[name]}.", DeprecationWarning, stacklevel=2
            )
            return namespace[renamed[name]]
        raise AttributeError(f"module {module_name!r} has no attribute {name!r}")

    return __getattr__
