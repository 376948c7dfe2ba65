"""The VDS curriculum (Section 3.2): candidates from the env's own goal distribution, each drawn with probability
proportional to f(std over the value ensemble of Q_k(s0, g, pi(s0, g))).

:class:`~sb3_vds.VDSCallback` builds it around the ensemble it trains.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch as th

from sb3_vds.curricula.base import GoalChoice, WeightedCurriculum, tile_candidates

if TYPE_CHECKING:
    from sb3_vds.curricula.vds.ensemble import QEnsemble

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


class VDSCurriculum(WeightedCurriculum):
    """Value Disagreement Sampling: weight f(delta(g)) for each candidate g, delta the ensemble's std.

    :param ensemble: the value ensemble (it knows the policy and how it sees observations)
    :param n_candidates: N, candidates per episode start (the paper: 1000)
    :param disagreement: f, a name of :data:`DISAGREEMENT_FUNCTIONS` or a callable on the std tensor
    :param score_batch_size: candidates scored per network pass (bounds memory for many candidates)
    """

    name = "vds"
    deferred = True

    def __init__(
        self,
        ensemble: QEnsemble,
        n_candidates: int = 1000,
        disagreement: str | Callable[[th.Tensor], th.Tensor] = "std",
        score_batch_size: int = 8192,
    ) -> None:
        super().__init__(n_candidates)
        self.ensemble = ensemble
        self.disagreement = disagreement
        self._f = resolve_disagreement(disagreement)
        self.score_batch_size = score_batch_size

    def weights(self, choice: GoalChoice, candidates: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """f(delta(g)) for every candidate, one batched pass over all starting envs and candidates.

        :param choice: the starting envs
        :param candidates: ``(n, N, *goal_shape)``
        :param stats: the choice's diagnostics: the disagreement's mean and maximum are added
        :return: ``(n, N)``
        """
        delta = self.disagreements(choice.observations, candidates)
        stats["disagreement_mean"] = float(delta.mean())
        stats["disagreement_max"] = float(delta.max())
        return self._f(delta).cpu().numpy()

    def disagreements(self, observations: dict[str, np.ndarray], candidates: np.ndarray) -> th.Tensor:
        """delta(s0, g) of every candidate: the std over the members of their clipped Q(s0, g, pi(s0, g)).

        :param observations: each starting env's first observation, each key ``(n, ...)``
        :param candidates: ``(n, N, *goal_shape)``
        :return: ``(n, N)``
        """
        n_envs, n_candidates = candidates.shape[:2]
        # The ensemble scores (s0, g, pi(s0, g)).
        tiled = tile_candidates(observations, candidates)
        deltas = []
        for start in range(0, n_envs * n_candidates, self.score_batch_size):
            chunk = {key: value[start : start + self.score_batch_size] for key, value in tiled.items()}
            deltas.append(self.ensemble.disagreement(chunk))
        return th.cat(deltas).reshape(n_envs, n_candidates)
