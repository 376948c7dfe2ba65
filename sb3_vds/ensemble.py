"""The value ensemble of VDS: K Q-functions batched in one module, each with its own target network.

Every member sees exactly what the policy sees: observations go through the actor's own preprocessing
and features extractor (so any normalisation the policy applies applies here too), and actions are the
current policy's deterministic actions, in the [-1, 1] scale of the replay buffer.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.utils import obs_as_tensor, polyak_update
from torch import nn


@th.no_grad()
def deterministic_actions(policy: BasePolicy, observations: dict[str, th.Tensor]) -> th.Tensor:
    """The policy's deterministic actions pi(o, g) for a batch of observations, through its own preprocessing.

    DDPG/TD3's actor output, SAC/TQC's squashed mean (VDS, Section 3.2: Q_k(s0, g, pi(s0, g)); MEGA scores its
    candidates with the critic at the same action).

    :param policy: the SB3 policy
    :param observations: a batch of dict observations (tensors on the policy's device), each key ``(B, ...)``
    :return: actions ``(B, A)`` in the buffer's [-1, 1] scale
    """
    actions = policy._predict(observations, deterministic=True)  # type: ignore[arg-type]
    return actions.float().reshape(len(actions), -1)


class BatchedLinear(nn.Module):
    """K independent linear layers applied with one batched matrix product.

    :param n_members: K
    :param in_features: input size
    :param out_features: output size
    """

    def __init__(self, n_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_members, 1, out_features))
        # Each member initialised like its own nn.Linear (uniform in +-1/sqrt(in_features)).
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """``(K, B, in) -> (K, B, out)``."""
        return th.baddbmm(self.bias, x, self.weight)


class BatchedMLP(nn.Module):
    """K independent ReLU MLPs ``in -> hidden... -> out`` evaluated together.

    :param n_members: K
    :param in_features: input size
    :param hidden_sizes: hidden layer sizes (the critic's 3 x 256 in the paper)
    :param out_features: output size
    """

    def __init__(self, n_members: int, in_features: int, hidden_sizes: Sequence[int], out_features: int = 1) -> None:
        super().__init__()
        sizes = [in_features, *hidden_sizes, out_features]
        layers: list[nn.Module] = []
        for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
            layers.append(BatchedLinear(n_members, n_in, n_out))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)
        self.n_members = n_members

    def forward(self, x: th.Tensor) -> th.Tensor:
        """``(K, B, in)`` (or ``(B, in)``, shared by all members) ``-> (K, B, out)``."""
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n_members, -1, -1)
        return self.net(x)


class QEnsemble(nn.Module):
    """K Q-functions Q_k(o, g, u) over the policy's features, trained by clipped TD learning.

    The features are the actor's, so o holds every key but the desired goal g, SB3's ``achieved_goal``
    included, as SB3's ``MultiInputPolicy`` critic sees it (redundant with the observation on the paper's tasks).

    :param policy: the SB3 policy (DDPG/TD3/SAC/TQC) whose actor gives actions and features
    :param gamma: discount factor of the model
    :param n_members: K (the paper uses 3)
    :param hidden_sizes: hidden sizes of every member (paper: the critic's 3 x 256)
    :param learning_rate: Adam learning rate (paper: 1e-3)
    :param tau: Polyak coefficient of the targets, SB3 convention, applied after every ensemble update (the
        paper's Polyak 0.95, Appendix D, i.e. tau = 0.05; an update once per 40-step cycle, as the original
        HER did for its policy, would be about 0.0013 per update, see ``sb3_vds.presets.CYCLE_EQUIVALENT_TAU``)
    :param clip_return: clip targets and scores to ``clip_range``
    :param clip_range: the discounted return's range under the env's rewards (:func:`sb3_vds.rewards.target_clip`);
        default ``(-1/(1-gamma), 0)``, sparse -1/0 rewards
    """

    def __init__(
        self,
        policy: BasePolicy,
        gamma: float,
        n_members: int = 3,
        hidden_sizes: Sequence[int] = (256, 256, 256),
        learning_rate: float = 1e-3,
        tau: float = 0.05,
        clip_return: bool = True,
        clip_range: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        actor = self._actor(policy)
        action_dim = int(np.prod(policy.action_space.shape))  # type: ignore[arg-type]
        in_features = int(actor.features_extractor.features_dim) + action_dim
        self.policy = [policy]  # a list, so that the policy is not a submodule (not saved, not optimised here)
        self.gamma = gamma
        self.n_members = n_members
        self.hidden_sizes = tuple(hidden_sizes)
        self.tau = tau
        default_range = (-1.0 / (1.0 - gamma), 0.0) if clip_range is None else (float(clip_range[0]), float(clip_range[1]))
        self.clip_range = default_range if clip_return else (-math.inf, math.inf)
        self.q_net = BatchedMLP(n_members, in_features, self.hidden_sizes)
        self.q_target = BatchedMLP(n_members, in_features, self.hidden_sizes)
        self.q_target.load_state_dict(self.q_net.state_dict())
        self.q_target.requires_grad_(False)
        # Fused: the same update in one kernel per step, as the stabilised policies' optimisers (policies.py).
        self.optimizer = th.optim.Adam(self.q_net.parameters(), lr=learning_rate, fused=True)
        self.to(policy.device)

    @staticmethod
    def _actor(policy: BasePolicy) -> Any:
        actor = getattr(policy, "actor", None)
        if actor is None or not hasattr(actor, "features_extractor"):
            raise TypeError(
                f"{type(policy).__name__} has no actor with a features extractor: VDS supports DDPG, TD3, SAC (SB3) and TQC "
                "(sb3-contrib)."
            )
        return actor

    @property
    def device(self) -> th.device:
        """Device of the ensemble's parameters."""
        return next(self.q_net.parameters()).device

    @th.no_grad()
    def features(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """Features of the observations as the actor sees them (its preprocessing and normalisation).

        :param observations: a batch of Dict observations as tensors, each key ``(B, ...)``
        :return: features ``(B, F)``
        """
        actor = self._actor(self.policy[0])
        return actor.extract_features(observations, actor.features_extractor).float()

    @th.no_grad()
    def policy_inputs(self, observations: dict[str, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """Features of the observations as the actor sees them, and the policy's deterministic actions.

        :param observations: a batch of dict observations (tensors on the policy's device)
        :return: features ``(B, F)`` and actions ``(B, A)`` in the buffer's [-1, 1] scale
        """
        features = self.features(observations)
        return features, deterministic_actions(self.policy[0], observations)

    def q_values(self, features: th.Tensor, actions: th.Tensor, target: bool = False) -> th.Tensor:
        """Q-values of all members.

        :param features: features ``(B, F)`` shared by the members, or ``(K, B, F)`` one batch per member
        :param actions: actions ``(B, A)`` or ``(K, B, A)``, as ``features``
        :param target: use the Polyak-averaged target members instead of the online ones
        :return: Q-values ``(K, B)``
        """
        net = self.q_target if target else self.q_net
        return net(th.cat([features, actions], dim=-1)).squeeze(-1)

    @th.no_grad()
    def clipped_values(self, observations: dict[str, np.ndarray]) -> th.Tensor:
        """clip(Q_k(s0, g, pi(s0, g))) of every member, per row of ``observations``.

        :param observations: dict of numpy arrays, one row per (start state, candidate goal)
        :return: ``(K, B)`` member values clipped to :attr:`clip_range`
        """
        obs = obs_as_tensor(observations, self.device)  # type: ignore[arg-type]
        features, actions = self.policy_inputs(obs)  # type: ignore[arg-type]
        return self.q_values(features, actions).clamp(*self.clip_range)

    def disagreement(self, observations: dict[str, np.ndarray]) -> th.Tensor:
        """delta(s0, g): std over members of clip(Q_k(s0, g, pi(s0, g))), per row of ``observations``.

        :param observations: dict of numpy arrays, one row per (start state, candidate goal)
        :return: ``(B,)`` standard deviations
        """
        return self.clipped_values(observations).std(dim=0, correction=0)

    def train_step(self, batch: DictReplayBufferSamples) -> float:
        """One gradient step of every member on its own slice of ``batch``; then the Polyak target update.

        :param batch: ``K * B`` transitions (already shuffled), member k takes rows ``k*B .. (k+1)*B - 1``
        :return: the mean over members of their TD losses
        """
        n = batch.actions.shape[0] // self.n_members
        if n == 0:
            raise ValueError(
                f"A batch of {batch.actions.shape[0]} transitions cannot be split among {self.n_members} members."
            )
        # The stored actions are the ones taken; only the next observations need the policy's action.
        features = self.features(batch.observations)  # type: ignore[arg-type]
        next_features, next_actions = self.policy_inputs(batch.next_observations)  # type: ignore[arg-type]

        def per_member(x: th.Tensor) -> th.Tensor:
            return x[: n * self.n_members].reshape(self.n_members, n, -1)

        actions = batch.actions.float().reshape(len(batch.actions), -1)
        with th.no_grad():
            next_q = self.q_values(per_member(next_features), per_member(next_actions), target=True)
            rewards = per_member(batch.rewards).squeeze(-1)
            not_done = 1.0 - per_member(batch.dones).squeeze(-1)
            discounts = per_member(batch.discounts).squeeze(-1) if batch.discounts is not None else self.gamma
            # Clipped TD target, as the original HER clips its critic's: clip(r + gamma Q'(o', g, pi(o', g)), -1/(1-gamma), 0).
            targets = (rewards + not_done * discounts * next_q).clamp(*self.clip_range)
        q = self.q_values(per_member(features), per_member(actions))
        # Sum over members of each member's mean squared error: each member's gradient is its own loss's.
        loss = ((q - targets) ** 2).mean(dim=1).sum()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        polyak_update(self.q_net.parameters(), self.q_target.parameters(), self.tau)
        return float(loss.item()) / self.n_members
