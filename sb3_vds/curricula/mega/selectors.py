"""MEGA and OMEGA goal selectors (Pitis, Chan, Zhao, Stadie, Ba: "Maximum Entropy Gain Exploration for Long
Horizon Multi-goal Reinforcement Learning", ICML 2020).

MEGA (Section 4) chooses, among candidate goals the agent has already achieved, the one of lowest density
under a kernel density estimate of the achieved goals, after excluding the candidates the agent's critic
deems out of reach (Q(s0, g, pi(s0, g)) below a cutoff that adapts to how often the chosen goals are reached).
OMEGA (Section 5) keeps the env's own desired goal with a probability alpha that grows as the achieved-goal
distribution comes to cover the desired-goal distribution.

Reward conventions. The cutoff's numbers are those of sparse -1/0 rewards (Fetch, the sb3_vds mazes). Here
the schedule always runs in -1/0 units, and a critic of 0/1 rewards (gymnasium-robotics' PointMaze/AntMaze) is
translated into them: a 0/1 reward is the -1/0 reward plus 1 at every step, so its Q-value is the -1/0 one plus
the all-ones discounted return, 1/(1-gamma) — exact when episodes end by truncation only (SB3 bootstraps
through time limits, as the 0/1 target clip ``[0, 1/(1-gamma)]`` assumes), approximate where reaching the goal
ends the episode. The logged cutoff is translated back into the env's own convention, comparable with the
logged Q-values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import obs_as_tensor

from sb3_vds.common.rewards import MINUS_ONE_ZERO, ZERO_ONE
from sb3_vds.curricula.mega.density import GaussianKDE
from sb3_vds.curricula.selectors import GoalSelector, ObsDict
from sb3_vds.curricula.vds.ensemble import deterministic_actions

#: The cutoff's start and ceiling, in -1/0 units.
INITIAL_CUTOFF = -3.0
#: Finished episodes between two adaptations of the cutoff.
CUTOFF_WINDOW = 10
#: At or above this share of reached goals the cutoff goes down by one (harder goals), at or below
#: :data:`RAISE_BELOW` up by one.
LOWER_ABOVE = 0.7
RAISE_BELOW = 0.3
#: OMEGA's b in alpha = 1 / max(b + mean log p_dg(dg) - mean log p_ag(dg), 1).
OMEGA_BIAS = -3.0


def value_offset(convention: str, gamma: float) -> float:
    """What to subtract from the env's Q-values to read them in -1/0 units (see the module's docstring).

    :param convention: ``"-1/0"`` or ``"0/1"`` (:func:`sb3_vds.common.rewards.reward_convention`)
    :param gamma: the model's discount
    :return: 0 for -1/0 rewards, 1/(1-gamma) for 0/1 rewards
    """
    if convention == MINUS_ONE_ZERO:
        return 0.0
    if convention == ZERO_ONE:
        return 1.0 / (1.0 - gamma)
    raise ValueError(f"Unknown reward convention {convention!r}; MEGA knows {[MINUS_ONE_ZERO, ZERO_ONE]}.")


class CriticValue:
    """Q(s, g, pi(s, g)) of the model's online critic and actor, for numpy observations, in batches.

    Observations go through the policy's own preprocessing (its normaliser included), the action is the
    policy's deterministic action (:func:`sb3_vds.curricula.vds.ensemble.deterministic_actions`). SB3's TD3/SAC critics have
    ``n_critics`` heads: the minimum over the heads is used, the pessimistic estimate their own targets take;
    TQC's quantile critics give each critic the mean of its quantiles, then the minimum over critics.

    :param policy: the SB3 policy (DDPG/TD3/SAC/TQC)
    :param batch_size: rows per network pass
    """

    def __init__(self, policy: BasePolicy, batch_size: int = 8192) -> None:
        if getattr(policy, "critic", None) is None or getattr(policy, "actor", None) is None:
            raise TypeError(f"{type(policy).__name__} has no actor and critic: MEGA supports DDPG, TD3, SAC and TQC.")
        self.policy = policy
        self.batch_size = batch_size

    @th.no_grad()
    def __call__(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        """Q-values, one per row.

        :param observations: dict of numpy arrays, one row per (state, goal)
        :return: ``(B,)`` float64
        """
        n_rows = len(observations["desired_goal"])
        values = []
        for start in range(0, n_rows, self.batch_size):
            chunk = {key: value[start : start + self.batch_size] for key, value in observations.items()}
            obs = obs_as_tensor(chunk, self.policy.device)  # type: ignore[arg-type]
            actions = deterministic_actions(self.policy, obs)  # type: ignore[arg-type]
            q = self.policy.critic(obs, actions)  # type: ignore[operator]
            if isinstance(q, (tuple, list)):
                heads = th.cat([head.reshape(len(actions), 1) for head in q], dim=1)
            else:
                heads = q.reshape(len(actions), q.shape[1], -1).mean(dim=2)  # TQC: (B, n_critics, n_quantiles)
            values.append(heads.amin(dim=1))
        return th.cat(values).double().cpu().numpy() if values else np.zeros(0)


class CutoffSchedule:
    """MEGA's achievability cutoff on Q, adapted to how often the behavioural goals are reached (-1/0 units).

    It starts at -3. Every :data:`CUTOFF_WINDOW` finished episodes, the share of them whose goal was reached at
    some step decides: at least 0.7, the cutoff goes down by one (harder goals allowed), not below the floor; at
    most 0.3, it goes up by one, not above -3. The floor is ``max(-(1 - r^(0.8 T)) / (1 - r), lowest candidate Q
    seen)`` with ``r = min(gamma, 0.99)``: the return of missing the goal for 80% of the episode, or less deep
    where no candidate was ever valued that low. A step down never raises the cutoff (a floor above it leaves it).

    :param gamma: the model's discount
    :param horizon: T, the episode length
    """

    def __init__(self, gamma: float, horizon: int) -> None:
        r = min(gamma, 0.99)
        self.horizon_floor = -(1.0 - r ** (0.8 * horizon)) / (1.0 - r)
        self.cutoff = INITIAL_CUTOFF
        self.min_q_seen = math.inf
        self.episodes = 0
        self.reached = 0
        self.changes = 0

    @property
    def floor(self) -> float:
        """The lowest the cutoff may go now (the horizon's bound alone before any candidate was valued)."""
        return self.horizon_floor if math.isinf(self.min_q_seen) else max(self.horizon_floor, self.min_q_seen)

    def observe(self, values: np.ndarray) -> None:
        """Note the candidates' Q-values (-1/0 units), for the floor."""
        if np.size(values):
            self.min_q_seen = min(self.min_q_seen, float(np.min(values)))

    def record(self, reached: np.ndarray) -> None:
        """Count finished episodes, in order, adapting the cutoff after every :data:`CUTOFF_WINDOW` of them.

        :param reached: per finished episode, whether its behavioural goal was reached at some step
        """
        for outcome in np.asarray(reached, dtype=bool).reshape(-1):
            self.episodes += 1
            self.reached += int(outcome)
            if self.episodes < CUTOFF_WINDOW:
                continue
            share = self.reached / self.episodes
            if share >= LOWER_ABOVE:
                lowered = max(self.cutoff - 1.0, min(self.floor, self.cutoff))
                self.changes += int(lowered != self.cutoff)
                self.cutoff = lowered
            elif share <= RAISE_BELOW:
                raised = min(self.cutoff + 1.0, INITIAL_CUTOFF)
                self.changes += int(raised != self.cutoff)
                self.cutoff = raised
            self.episodes = self.reached = 0

    def get_state(self) -> dict[str, Any]:
        """The cutoff, the lowest Q seen and the window's counts."""
        return {
            "cutoff": self.cutoff,
            "min_q_seen": self.min_q_seen,
            "episodes": self.episodes,
            "reached": self.reached,
            "changes": self.changes,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`'s output."""
        self.cutoff = float(state["cutoff"])
        self.min_q_seen = float(state["min_q_seen"])
        self.episodes, self.reached, self.changes = int(state["episodes"]), int(state["reached"]), int(state["changes"])


class MinimumDensitySelector(GoalSelector):
    """MEGA (Section 4): among the candidates whose Q(s0, g, pi(s0, g)) reaches the cutoff, the one of lowest
    achieved-goal density (deterministic; if no candidate reaches the cutoff, the one of highest Q).

    :param density: the achieved goals' density estimate (fitted)
    :param values: ``values(observations) -> (B,)``, Q of each row (:class:`CriticValue`)
    :param cutoff: the cutoff schedule (-1/0 units)
    :param value_offset: subtracted from ``values`` to read them in -1/0 units (:func:`value_offset`)
    """

    def __init__(
        self,
        density: GaussianKDE,
        values: Callable[[ObsDict], np.ndarray],
        cutoff: CutoffSchedule,
        value_offset: float = 0.0,
    ) -> None:
        super().__init__()
        self.density = density
        self.values = values
        self.cutoff = cutoff
        self.value_offset = float(value_offset)

    def q_values(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Q(s0, g, pi(s0, g)) of every candidate in the env's own convention, one batched pass.

        :param observations: the first observation of each starting env, each key ``(n_envs, ...)``
        :param candidates: ``(n_envs, n_candidates, goal_dim)``
        :return: ``(n_envs, n_candidates)``
        """
        n_envs, n_candidates = candidates.shape[:2]
        # Each env's s0 tiled over its candidates, the goal replaced, as the policy would see the episode start.
        tiled = {key: np.repeat(value, n_candidates, axis=0) for key, value in observations.items()}
        tiled["desired_goal"] = candidates.reshape(n_envs * n_candidates, -1).astype(observations["desired_goal"].dtype)
        return np.asarray(self.values(tiled), dtype=np.float64).reshape(n_envs, n_candidates)

    def _minimum_density(self, log_density: np.ndarray, q: np.ndarray) -> np.ndarray:
        """argmin density among the candidates at or above the cutoff, per env (argmax Q where none is)."""
        eligible = q - self.value_offset >= self.cutoff.cutoff
        chosen = np.where(eligible, log_density, np.inf).argmin(axis=1)
        nothing = ~eligible.any(axis=1)
        chosen[nothing] = q[nothing].argmax(axis=1)
        self.last_stats["excluded_share"] = float(1.0 - eligible.mean())
        return chosen

    def _record(self, log_density: np.ndarray, q: np.ndarray, chosen: np.ndarray, alpha: float) -> None:
        rows = np.arange(len(chosen))
        self.last_stats["chosen_log_density"] = float(np.mean(log_density[rows, chosen]))
        self.last_stats["chosen_q"] = float(np.mean(q[rows, chosen]))
        self.last_stats["cutoff"] = self.cutoff.cutoff + self.value_offset
        self.last_stats["alpha"] = alpha

    def choose(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """MEGA's choice per env, statistics in :attr:`last_stats`.

        :param observations: the first observation of each starting env
        :param candidates: ``(n_envs, n_candidates, goal_dim)``
        :return: the chosen candidate's index per env
        """
        q = self.q_values(observations, candidates)
        self.cutoff.observe(q - self.value_offset)
        log_density = self.density.log_density(candidates.reshape(*candidates.shape[:2], -1))
        chosen = self._minimum_density(log_density, q)
        self._record(log_density, q, chosen, alpha=0.0)
        return chosen

    def score(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """The choice as weights: 1 for MEGA's candidate, 0 for the others (:meth:`select` is that draw).

        :param observations: the first observation of each starting env
        :param candidates: ``(n_envs, n_candidates, goal_dim)``
        :return: ``(n_envs, n_candidates)``
        """
        weights = np.zeros(candidates.shape[:2])
        weights[np.arange(len(weights)), self.choose(observations, candidates)] = 1.0
        return weights

    def select(self, observations: ObsDict, candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """MEGA's deterministic choice (``rng`` is not drawn from).

        :param observations: the first observation of each starting env
        :param candidates: ``(n_envs, n_candidates, goal_dim)``
        :param rng: the curriculum's generator (unused)
        :return: the chosen candidate's index per env
        """
        return self.choose(observations, candidates)


class OmegaSelector(MinimumDensitySelector):
    """OMEGA (Section 5): with probability alpha, the env's own desired goal, unless its Q is below the cutoff;
    otherwise MEGA's choice.

    The env's own goal is the last candidate: :class:`~sb3_vds.MEGACallback` appends the start observation's
    ``desired_goal`` (as the env drew it, :attr:`~sb3_vds.VecGoalCurriculum.own_goals`) to the achieved goals it
    proposes. A last candidate that differs from the observation's ``desired_goal`` (another proposer's) is
    never kept, and MEGA chooses among the others.

    :param density: the achieved goals' density estimate (fitted)
    :param values: Q of each row (:class:`CriticValue`)
    :param cutoff: the cutoff schedule (-1/0 units)
    :param value_offset: see :class:`MinimumDensitySelector`
    :param alpha: the probability of keeping the env's goal (0: pure MEGA, as OMEGA starts)
    """

    def __init__(
        self,
        density: GaussianKDE,
        values: Callable[[ObsDict], np.ndarray],
        cutoff: CutoffSchedule,
        value_offset: float = 0.0,
        alpha: float = 0.0,
    ) -> None:
        super().__init__(density, values, cutoff, value_offset)
        self.alpha = alpha

    def choose_with(self, observations: ObsDict, candidates: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """OMEGA's choice given one uniform number per env (kept where it is below alpha).

        :param observations: the first observation of each starting env
        :param candidates: ``(n_envs, n_candidates + 1, goal_dim)``, the env's own goal last
        :param uniforms: ``(n_envs,)`` in [0, 1)
        :return: the chosen candidate's index per env (``n_candidates`` for the env's own goal)
        """
        n_envs, n_columns = candidates.shape[:2]
        q = self.q_values(observations, candidates)
        self.cutoff.observe(q - self.value_offset)
        log_density = self.density.log_density(candidates.reshape(n_envs, n_columns, -1))
        chosen = self._minimum_density(log_density[:, :-1], q[:, :-1])
        own = observations["desired_goal"].reshape(n_envs, -1)
        # Compared as the observation holds it (float32 for most envs), the precision the env's goal came in.
        offered = np.all(candidates[:, -1].reshape(n_envs, -1).astype(own.dtype) == own, axis=1)
        reachable = q[:, -1] - self.value_offset >= self.cutoff.cutoff
        keep = offered & (uniforms < self.alpha) & reachable
        chosen = np.where(keep, n_columns - 1, chosen)
        self._record(log_density, q, chosen, alpha=self.alpha)
        self.last_stats["own_goal_share"] = float(keep.mean())
        return chosen

    def choose(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """OMEGA's choice as if no env kept its own goal's draw (alpha's draw needs a generator: :meth:`select`)."""
        return self.choose_with(observations, candidates, np.ones(len(candidates)))

    def select(self, observations: ObsDict, candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """OMEGA's choice; one uniform number per env is drawn from ``rng``, whatever alpha.

        :param observations: the first observation of each starting env
        :param candidates: ``(n_envs, n_candidates + 1, goal_dim)``, the env's own goal last
        :param rng: the curriculum's generator
        :return: the chosen candidate's index per env
        """
        return self.choose_with(observations, candidates, rng.random(len(candidates)))


def omega_alpha(achieved: GaussianKDE, desired_goals: np.ndarray, bias: float = OMEGA_BIAS) -> float:
    """OMEGA's alpha = 1 / max(b + mean log p_dg(dg) - mean log p_ag(dg), 1) over the desired goals ``dg``.

    p_dg is a KDE of ``desired_goals`` with the achieved-goal estimate's bandwidth and z-scoring statistics,
    so that both log-densities are in the same coordinates.

    :param achieved: the achieved goals' density estimate (fitted)
    :param desired_goals: the env's own desired goals ``(m, goal_dim)`` (OMEGA: 1,000 of them)
    :param bias: b (OMEGA: -3)
    :return: alpha in (0, 1]
    """
    desired = GaussianKDE(achieved.bandwidth).fit(desired_goals, mean=achieved.mean, std=achieved.std)
    goals = np.asarray(desired_goals, dtype=np.float64).reshape(len(desired_goals), -1)
    gap = bias + float(np.mean(desired.log_density(goals))) - float(np.mean(achieved.log_density(goals)))
    return 1.0 / max(gap, 1.0)
