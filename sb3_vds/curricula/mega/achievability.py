"""Which goals MEGA deems within reach (Pitis, Chan, Zhao, Stadie, Ba: "Maximum Entropy Gain Exploration for Long
Horizon Multi-goal Reinforcement Learning", ICML 2020, Section 4): the critic's Q(s0, g, pi(s0, g)) of a candidate
against a cutoff that adapts to how often the chosen goals are reached.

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
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import obs_as_tensor

from sb3_vds.common.rewards import MINUS_ONE_ZERO, ZERO_ONE
from sb3_vds.curricula.vds.ensemble import deterministic_actions

#: The cutoff's start and ceiling, in -1/0 units.
INITIAL_CUTOFF = -3.0
#: Finished episodes between two adaptations of the cutoff.
CUTOFF_WINDOW = 10
#: At or above this share of reached goals the cutoff goes down by one (harder goals), at or below
#: :data:`RAISE_BELOW` up by one.
LOWER_ABOVE = 0.7
RAISE_BELOW = 0.3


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
    :param max_episode_steps: T, the episode length
    """

    def __init__(self, gamma: float, max_episode_steps: int) -> None:
        r = min(gamma, 0.99)
        #: The floor's bound from T alone: the return of missing the goal for 80% of the episode.
        self.episode_floor = -(1.0 - r ** (0.8 * max_episode_steps)) / (1.0 - r)
        self.cutoff = INITIAL_CUTOFF
        self.min_q_seen = math.inf
        self.episodes = 0
        self.reached = 0
        self.changes = 0

    @property
    def floor(self) -> float:
        """The lowest the cutoff may go now (:attr:`episode_floor` alone before any candidate was valued)."""
        return self.episode_floor if math.isinf(self.min_q_seen) else max(self.episode_floor, self.min_q_seen)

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
