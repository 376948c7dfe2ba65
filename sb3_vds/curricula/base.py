"""The curriculum contract: where a training episode's candidate goals come from, and how one of them is selected.

A :class:`Curriculum` is built once, with everything it needs, and never reconfigured from outside:

- :meth:`Curriculum.propose` says where the candidates come from: ``None`` for the envs' own goal distributions
  (the :class:`~sb3_vds.VecGoalCurriculum` draws :attr:`Curriculum.n_candidates` from each starting env), or an
  array of candidates (MEGA: achieved goals from the replay buffer);
- :meth:`Curriculum.select` picks one candidate per starting env and returns it with its diagnostics (the logged
  ``vds/*``, ``mega/*`` statistics);
- what the curriculum learns from the replay buffer (VDS's value ensemble, MEGA's densities) is its callback's
  (:class:`~sb3_vds.curricula.callback.CurriculumCallback`), which builds the curriculum when it attaches to the
  model and hands it to the wrapper, the one place where goals are set.

Uniform goals (plain HER), VDS, MEGA and OMEGA are implementations of it; :mod:`sb3_vds.curricula.registry`
names them.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from sb3_vds.common._validation import check_int

#: Observations of the starting envs: each key ``(n_envs, ...)``.
ObsDict = dict[str, np.ndarray]


def tile_candidates(observations: ObsDict, candidates: np.ndarray) -> ObsDict:
    """The rows (s0, g) a curriculum scores: each starting env's first observation repeated once per candidate, its
    ``desired_goal`` replaced by the candidate (in the observation's goal shape and dtype).

    :param observations: each starting env's first observation, each key ``(n, ...)``
    :param candidates: ``(n, N, *goal_shape)``
    :return: each key ``(n * N, ...)``, env by env
    """
    n_envs, n_candidates = candidates.shape[:2]
    goal = observations["desired_goal"]
    tiled = {key: np.repeat(value, n_candidates, axis=0) for key, value in observations.items()}
    tiled["desired_goal"] = candidates.reshape(n_envs * n_candidates, *goal.shape[1:]).astype(goal.dtype)
    return tiled


@dataclass(frozen=True)
class GoalChoice:
    """What a curriculum sees when episodes start: one row per starting env.

    :param observations: each starting env's first observation, each key ``(n, ...)``
    :param env_goals: the goals the envs drew themselves for these episodes, ``(n, *goal_shape)`` (OMEGA may keep
        them; the observations' ``desired_goal`` holds the same values)
    :param env_indices: the starting envs' indices in the vec env, ``(n,)``
    """

    observations: ObsDict
    env_goals: np.ndarray
    env_indices: np.ndarray

    @property
    def n_envs(self) -> int:
        """How many envs start an episode."""
        return len(self.env_indices)


class Selection(NamedTuple):
    """A curriculum's choice: the index of the chosen candidate per starting env, and what to log about it.

    :param chosen: ``(n,)`` indices into the candidates' second axis
    :param stats: diagnostics of this choice (averaged over choices when logged; ``*_max`` keys: maxima)
    """

    chosen: np.ndarray
    stats: dict[str, float]


class Curriculum(ABC):
    """Base class of the curricula (see the module's docstring).

    :param n_candidates: N, candidates per episode start
    """

    #: The curriculum's name (``--curriculum``, the method label), set by each implementation.
    name: str = ""
    #: Whether the goals of episodes begun at SB3's auto-reset are chosen right before their first action (after the
    #: training phase in between, which the scores should see) rather than at once; the callback chooses them then.
    deferred: ClassVar[bool] = False

    def __init__(self, n_candidates: int = 1000) -> None:
        self.n_candidates = check_int(type(self).__name__, "n_candidates", n_candidates, 1, 1000)

    def propose(self, choice: GoalChoice, rng: np.random.Generator) -> np.ndarray | None:
        """The candidates of the starting envs, or None for :attr:`n_candidates` draws from each env's own goal
        distribution.

        :param choice: the starting envs
        :param rng: the curriculum's generator
        :return: ``(n, N, *goal_shape)`` candidates, or None
        """
        return None

    @abstractmethod
    def select(self, choice: GoalChoice, candidates: np.ndarray, rng: np.random.Generator) -> Selection:
        """One candidate per starting env.

        :param choice: the starting envs
        :param candidates: ``(n, N, *goal_shape)``
        :param rng: the curriculum's generator
        :return: the chosen indices and the choice's diagnostics
        """


class WeightedCurriculum(Curriculum):
    """A curriculum that draws each goal with probability proportional to a weight of each candidate, p = w / sum w,
    falling back to uniform where the weights sum to about 0 or are not finite (Appendix E: a constant f is uniform
    sampling). Subclasses give :meth:`weights`.

    :param n_candidates: N, candidates per episode start
    """

    def __init__(self, n_candidates: int = 1000) -> None:
        super().__init__(n_candidates)
        self._warned_fallback = False

    @abstractmethod
    def weights(self, choice: GoalChoice, candidates: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """Non-negative weights of the candidates.

        :param choice: the starting envs
        :param candidates: ``(n, N, *goal_shape)``
        :param stats: the choice's diagnostics, to add to
        :return: ``(n, N)``
        """

    def probabilities(self, choice: GoalChoice, candidates: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """p(g) proportional to the weights, per env; uniform where their total is ~0 or not finite.

        :param choice: the starting envs
        :param candidates: ``(n, N, *goal_shape)``
        :param stats: the choice's diagnostics, to add to
        :return: ``(n, N)``, rows summing to 1
        """
        weights = np.array(self.weights(choice, candidates, stats), dtype=np.float64)
        if weights.shape != candidates.shape[:2]:
            raise ValueError(
                f"{type(self).__name__}.weights must return one weight per candidate, shape {candidates.shape[:2]}, "
                f"got {weights.shape}."
            )
        if np.any(weights < 0):
            raise ValueError(f"{type(self).__name__} returned negative weights: f must map disagreement to weights >= 0.")
        totals = weights.sum(axis=1, keepdims=True)
        degenerate = ~np.all(np.isfinite(weights), axis=1) | (totals[:, 0] <= 1e-12)
        if np.any(degenerate):
            if not self._warned_fallback:
                warnings.warn(
                    f"{type(self).__name__}: the candidates' weights sum to ~0 or are not finite; sampling these goals "
                    "uniformly (warned once; training goes on). Expected early on, while an untrained ensemble's "
                    "values are all clipped to the same bound.",
                    RuntimeWarning,
                )
                self._warned_fallback = True
            weights[degenerate] = 1.0
            totals[degenerate] = weights.shape[1]
        return weights / totals

    def select(self, choice: GoalChoice, candidates: np.ndarray, rng: np.random.Generator) -> Selection:
        """One candidate per env drawn with probability p; one uniform number per env is drawn from ``rng``.

        :param choice: the starting envs
        :param candidates: ``(n, N, *goal_shape)``
        :param rng: the curriculum's generator
        :return: the chosen indices, and the normalised entropy of p (``p_entropy``) with the weights' diagnostics
        """
        stats: dict[str, float] = {}
        probs = self.probabilities(choice, candidates, stats)
        # Inverse-CDF draw: one uniform per env, vectorised over envs.
        cdf = np.cumsum(probs, axis=1)
        uniforms = rng.random(len(probs))[:, None] * cdf[:, -1:]
        indices = np.minimum((cdf <= uniforms).sum(axis=1), probs.shape[1] - 1)
        n_candidates = probs.shape[1]
        entropy = -np.sum(np.where(probs > 0, probs * np.log(np.maximum(probs, 1e-300)), 0.0), axis=1)
        stats["p_entropy"] = float(np.mean(entropy / np.log(n_candidates))) if n_candidates > 1 else 1.0
        return Selection(indices, stats)


class UniformCurriculum(WeightedCurriculum):
    """Every candidate equally likely: the env's own goal distribution, i.e. plain HER.

    :param n_candidates: N, candidates per episode start (1 is the env's own draw; more give the same distribution)
    """

    name = "uniform"

    def weights(self, choice: GoalChoice, candidates: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """Constant weights.

        :param choice: the starting envs (unused)
        :param candidates: ``(n, N, *goal_shape)``
        :param stats: the choice's diagnostics (unchanged)
        :return: ones ``(n, N)``
        """
        return np.ones(candidates.shape[:2])
