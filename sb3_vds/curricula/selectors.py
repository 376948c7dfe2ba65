"""Deprecated: sb3_vds 0.5's goal selectors (a ``score`` of the candidates), replaced by the curriculum contract of
:mod:`sb3_vds.curricula.base` (removed in 0.7).

A :class:`GoalSelector` still works as ``VecGoalCurriculum(venv, selector=...)``, with a ``DeprecationWarning``: it
is adapted into a :class:`~sb3_vds.curricula.base.WeightedCurriculum` whose weights are its scores. Write a
``WeightedCurriculum`` (its ``weights``) or a ``Curriculum`` (its ``select``) instead.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod

import numpy as np

from sb3_vds.curricula.base import GoalChoice, ObsDict, WeightedCurriculum
from sb3_vds.curricula.vds.curriculum import DISAGREEMENT_FUNCTIONS, resolve_disagreement

__all__ = ["DISAGREEMENT_FUNCTIONS", "GoalSelector", "ObsDict", "UniformGoalSelector", "resolve_disagreement"]


class GoalSelector(ABC):
    """Deprecated: sb3_vds 0.5's selector, weights from :meth:`score` (see the module's docstring)."""

    def __init__(self) -> None:
        warnings.warn(
            f"{type(self).__name__}: GoalSelector is deprecated (removed in 0.7): write a "
            "sb3_vds.curricula.base.WeightedCurriculum (its weights) or Curriculum (its select) instead.",
            DeprecationWarning,
            stacklevel=2,
        )
        self.last_stats: dict[str, float] = {}

    @abstractmethod
    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Non-negative weights ``(n_envs, n_candidates)`` of the candidates ``(n_envs, n_candidates, goal_dim)``."""


class UniformGoalSelector(GoalSelector):
    """Deprecated: :class:`~sb3_vds.curricula.base.UniformCurriculum`."""

    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Constant weights."""
        return np.ones(candidates.shape[:2])


class SelectorCurriculum(WeightedCurriculum):
    """A deprecated :class:`GoalSelector` as a curriculum: its scores are the weights.

    :param selector: the selector
    :param n_candidates: N, candidates per episode start
    """

    def __init__(self, selector: GoalSelector, n_candidates: int = 1000) -> None:
        if not callable(getattr(selector, "score", None)):
            raise TypeError(f"selector must be a GoalSelector with a score method, got {type(selector).__name__}.")
        super().__init__(n_candidates)
        self.selector = selector

    def weights(self, choice: GoalChoice, candidates: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """The selector's scores, its ``last_stats`` as the choice's diagnostics."""
        scores = self.selector.score(choice.observations, candidates)
        stats.update(getattr(self.selector, "last_stats", {}))
        return scores
