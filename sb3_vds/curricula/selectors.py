"""Goal selectors: score the proposed candidate goals, then draw one with probability proportional to the score.

Candidates are *proposed* by the env's own goal distribution (:mod:`sb3_vds.envs.goal_sources`); a *selector*
chooses among them. A selector implements one method, :meth:`GoalSelector.score`, over the start observations and the candidate
goals; the weighted choice (with its fall-back to uniform) lives once, in :class:`GoalSelector`. Uniform
sampling, i.e. plain HER, is the same machinery with a constant score (Appendix E: with a constant f, "VDS is
reduced to uniform goal sampling").
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th

if TYPE_CHECKING:
    from sb3_vds.curricula.vds.ensemble import QEnsemble

#: Observations of the resetting envs: each key ``(n_envs, ...)``.
ObsDict = dict[str, np.ndarray]

#: Monotone maps from the ensemble's standard deviation delta to an (unnormalised) weight, Appendix E.
#: ``tanh`` is tanh of the variance, as the authors' code computes it (Appendix E writes tanh(delta); pass
#: ``th.tanh`` for that).
DISAGREEMENT_FUNCTIONS: dict[str, Callable[[th.Tensor], th.Tensor]] = {
    "std": lambda delta: delta,
    "var": lambda delta: delta**2,
    "tanh": lambda delta: th.tanh(delta**2),
    "exp": th.exp,
    "uniform": th.ones_like,
}


def resolve_disagreement(disagreement: str | Callable[[th.Tensor], th.Tensor]) -> Callable[[th.Tensor], th.Tensor]:
    """Turn a name of :data:`DISAGREEMENT_FUNCTIONS` or a callable into the function f.

    :param disagreement: ``"std"``, ``"var"``, ``"tanh"``, ``"exp"``, ``"uniform"``, or ``f(delta) -> weights``
    :return: the function
    """
    if callable(disagreement):
        return disagreement
    if disagreement not in DISAGREEMENT_FUNCTIONS:
        raise ValueError(
            f"Unknown disagreement function {disagreement!r}: use one of {sorted(DISAGREEMENT_FUNCTIONS)} or a callable "
            "mapping the ensemble's standard deviation (a tensor) to non-negative weights."
        )
    return DISAGREEMENT_FUNCTIONS[disagreement]


class GoalSelector(ABC):
    """Base class: candidate scoring is the subclass's, the weighted draw and its statistics are here.

    ``last_stats`` keeps statistics of the latest draw (normalised entropy of p and, for scorers that
    have one, the disagreement) for logging.
    """

    def __init__(self) -> None:
        self.last_stats: dict[str, float] = {}
        self._warned_fallback = False

    @abstractmethod
    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Non-negative weights of the candidates.

        :param observations: the first observation of each resetting env, each key ``(n_envs, ...)``
        :param candidates: candidate goals ``(n_envs, n_candidates, goal_dim)``
        :return: weights ``(n_envs, n_candidates)``
        """

    def probabilities(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """p(g) proportional to the score, per env; uniform where the total is ~0 or not finite.

        :param observations: see :meth:`score`
        :param candidates: see :meth:`score`
        :return: probabilities ``(n_envs, n_candidates)``, rows sum to 1
        """
        weights = np.array(self.score(observations, candidates), dtype=np.float64)
        if weights.shape != candidates.shape[:2]:
            raise ValueError(f"score() must return weights of shape {candidates.shape[:2]}, got {weights.shape}.")
        if np.any(weights < 0):
            raise ValueError(f"{type(self).__name__} returned negative weights: f must map disagreement to weights >= 0.")
        totals = weights.sum(axis=1, keepdims=True)
        # Appendix E: a constant f is uniform sampling; fall back to it when the weights carry no information.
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

    def select(self, observations: ObsDict, candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Select one candidate per env, drawn with probability p.

        :param observations: see :meth:`score`
        :param candidates: see :meth:`score`
        :param rng: the curriculum's generator (one uniform number per env is drawn)
        :return: index of the chosen candidate per env ``(n_envs,)``
        """
        probs = self.probabilities(observations, candidates)
        # Inverse-CDF draw: one uniform per env, vectorised over envs.
        cdf = np.cumsum(probs, axis=1)
        uniforms = rng.random(len(probs))[:, None] * cdf[:, -1:]
        indices = np.minimum((cdf <= uniforms).sum(axis=1), probs.shape[1] - 1)
        n_candidates = probs.shape[1]
        entropy = -np.sum(np.where(probs > 0, probs * np.log(np.maximum(probs, 1e-300)), 0.0), axis=1)
        self.last_stats["p_entropy"] = float(np.mean(entropy / np.log(n_candidates))) if n_candidates > 1 else 1.0
        return indices


class UniformGoalSelector(GoalSelector):
    """Every candidate has the same weight: the env's own goal distribution, i.e. plain HER."""

    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Constant weights: every candidate equally likely.

        :param observations: the first observation of each resetting env (unused)
        :param candidates: candidate goals ``(n_envs, n_candidates, goal_dim)``
        :return: ones ``(n_envs, n_candidates)``
        """
        return np.ones(candidates.shape[:2])


class ValueDisagreementSelector(GoalSelector):
    """VDS (Section 3.2): weight f(std over the ensemble of Q_k(s0, g, pi(s0, g))) for each candidate g.

    :param ensemble: the value ensemble (it also knows the policy and how the policy sees observations)
    :param disagreement: f, a name of :data:`DISAGREEMENT_FUNCTIONS` or a callable on the std tensor
    :param score_batch_size: candidates scored per network pass (bounds memory for many candidates)
    """

    def __init__(
        self,
        ensemble: QEnsemble,
        disagreement: str | Callable[[th.Tensor], th.Tensor] = "std",
        score_batch_size: int = 8192,
    ) -> None:
        super().__init__()
        self.ensemble = ensemble
        self.disagreement = disagreement
        self._f = resolve_disagreement(disagreement)
        self.score_batch_size = score_batch_size

    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """f(delta(g)) for every candidate, one batched pass over all envs and candidates.

        :param observations: the first observation of each resetting env, each key ``(n_envs, ...)``
        :param candidates: candidate goals ``(n_envs, n_candidates, goal_dim)``
        :return: weights ``(n_envs, n_candidates)``
        """
        n_envs, n_candidates = candidates.shape[:2]
        # Tile each env's s0 over its candidates, goal replaced: the ensemble scores (s0, g, pi(s0, g)).
        tiled: dict[str, Any] = {key: np.repeat(value, n_candidates, axis=0) for key, value in observations.items()}
        tiled["desired_goal"] = candidates.reshape(n_envs * n_candidates, -1).astype(observations["desired_goal"].dtype)
        deltas = []
        for start in range(0, n_envs * n_candidates, self.score_batch_size):
            chunk = {key: value[start : start + self.score_batch_size] for key, value in tiled.items()}
            deltas.append(self.ensemble.disagreement(chunk))
        delta = th.cat(deltas).reshape(n_envs, n_candidates)
        weights = self._f(delta)
        self.last_stats["disagreement_mean"] = float(delta.mean())
        self.last_stats["disagreement_max"] = float(delta.max())
        return weights.cpu().numpy()
