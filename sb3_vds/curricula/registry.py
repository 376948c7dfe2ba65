"""Curricula by name: what ``--curriculum NAME``, the zoo's conf files and a method label (``ddpg+her+NAME``) name.

A name maps to the callback class that builds and trains its curriculum, with the settings that make it that
curriculum (``omega`` for OMEGA); uniform goals (plain HER) need no callback. :func:`register_curriculum` adds a
curriculum: one module with its :class:`~sb3_vds.curricula.base.Curriculum` and its callback, and one line::

    register_curriculum("achieved", AchievedGoalCallback)

after which ``python -m sb3_vds.train --curriculum achieved`` trains it (with ``--gym-packages`` naming the module
that registers it) and ``make_curriculum_callback("achieved")`` builds its callback.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.mega.callback import MEGACallback
from sb3_vds.curricula.vds.callback import VDSCallback

#: A curriculum's name: lower-case letters and digits, as a method label spells it.
_NAME = re.compile(r"[a-z][a-z0-9]*")
#: Names a method label gives other meanings.
_RESERVED = ("her",)


@dataclass(frozen=True)
class RegisteredCurriculum:
    """A curriculum's entry: its callback class (None for uniform goals) and the settings that make it this one.

    :param callback: the callback class
    :param settings: keyword arguments the callback always gets (OMEGA: ``omega=True``)
    """

    callback: type[CurriculumCallback] | None
    settings: dict[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, RegisteredCurriculum] = {}


def register_curriculum(name: str, callback: type[CurriculumCallback] | None, replace: bool = False, **settings: Any) -> None:
    """Make ``name`` a curriculum, trained by ``callback(**settings, **user settings)``.

    :param name: lower-case letters and digits (``"vds"``, ``"omega"``)
    :param callback: a :class:`~sb3_vds.curricula.callback.CurriculumCallback` subclass; None: no callback (uniform)
    :param replace: allow replacing a registered name
    :param settings: the callback's arguments that make it this curriculum
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name in _RESERVED:
        raise ValueError(
            f"register_curriculum: {name!r} cannot name a curriculum: use lower-case letters and digits (e.g. "
            f"'achieved'), not {list(_RESERVED)}."
        )
    if callback is not None and not (isinstance(callback, type) and issubclass(callback, CurriculumCallback)):
        raise TypeError(
            f"register_curriculum({name!r}, ...): the callback must be a CurriculumCallback subclass, got {callback!r}."
        )
    if name in _REGISTRY and not replace:
        raise ValueError(f"register_curriculum: {name!r} is registered already; pass replace=True to replace it.")
    _REGISTRY[name] = RegisteredCurriculum(callback, dict(settings))


def curriculum_names() -> tuple[str, ...]:
    """The registered curricula, the built-in ones first."""
    return tuple(_REGISTRY)


def registered_curriculum(name: str) -> RegisteredCurriculum:
    """The entry of ``name``, or a ValueError listing the registered names.

    :param name: a curriculum's name
    :return: its entry
    """
    if name not in _REGISTRY:
        raise ValueError(
            f"Unknown curriculum {name!r}: use one of {list(_REGISTRY)}, or register yours with "
            "sb3_vds.curricula.registry.register_curriculum(name, callback_class)."
        )
    return _REGISTRY[name]


def make_curriculum_callback(name: str, **settings: Any) -> CurriculumCallback | None:
    """The callback that trains curriculum ``name`` (None for uniform goals).

    :param name: a registered curriculum
    :param settings: the callback's other arguments (e.g. VDS's ``ensemble_size``)
    :return: the callback, to pass to ``model.learn(..., callback=...)``
    """
    entry = registered_curriculum(name)
    if entry.callback is None:
        if settings:
            raise ValueError(f"The {name} curriculum has no settings, got {sorted(settings)}.")
        return None
    return entry.callback(**entry.settings, **settings)


register_curriculum("uniform", None)
register_curriculum("vds", VDSCallback)
register_curriculum("mega", MEGACallback, omega=False)
register_curriculum("omega", MEGACallback, omega=True)
