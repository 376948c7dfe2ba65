"""The value ensemble of VDS: K Q-functions batched in one module, each with its own target network.

As the authors' value ensemble (Section 3.2, Appendix D, and their code): each member is an MLP Q(o, g, u) with its
own target network, trained on real transitions by clipped TD learning towards the current policy's deterministic
actions (in the [-1, 1] scale of the replay buffer); the targets move by Polyak 0.95 once per training cycle.

The updates can run in a worker process beside the policy's training (:meth:`QEnsemble.train_in_background`,
:mod:`sb3_vds.curricula.vds.worker`), on a frozen copy of the actor and on batches drawn beforehand: the same
computation as running them first, so the same numbers, and every reader of the ensemble waits for them.
"""

from __future__ import annotations

import copy
import itertools
import math
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.preprocessing import get_flattened_obs_dim, is_image_space, preprocess_obs
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn

from sb3_vds._deprecation import renamed_argument
from sb3_vds.common.normalization import ObsNormalizer
from sb3_vds.curricula.vds.worker import EnsembleWorker, can_fork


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


#: Precisions of the actor's passes for the ensemble (next actions of its TD targets, candidates' pi(s0, g)).
ACTOR_PRECISIONS = ("auto", "float32", "bfloat16")


#: The CPU instruction sets with bfloat16 matrix products, by the name of the check torch offers for each.
BFLOAT16_INSTRUCTIONS = {"amx_tile": "_is_amx_tile_supported", "avx512_bf16": "_is_avx512_bf16_supported"}


def bfloat16_instructions(device: th.device) -> list[str]:
    """The instruction sets of :data:`BFLOAT16_INSTRUCTIONS` that ``device`` has, as torch finds them: AMX tiles
    (Intel) or AVX512-BF16 (AMD Zen 4 and later, Intel Cooper Lake).

    :param device: the ensemble's device
    :return: their names; empty for a CPU without them (where bfloat16 is emulated) and for other devices
    """
    if device.type != "cpu":
        return []
    checks = {name: getattr(th.cpu, check, None) for name, check in BFLOAT16_INSTRUCTIONS.items()}
    return [name for name, check in checks.items() if check is not None and check()]


def fast_bfloat16(device: th.device) -> bool:
    """Whether ``device`` is a CPU with bfloat16 matrix instructions (:func:`bfloat16_instructions`), where
    bfloat16 products are several times faster than float32's; elsewhere (e.g. AVX2-only CPUs) bfloat16 is
    emulated.

    :param device: the ensemble's device
    :return: True on such a CPU
    """
    return bool(bfloat16_instructions(device))


def actor_dtype(precision: str, device: th.device) -> th.dtype:
    """The dtype of the ensemble's actor passes for ``precision`` (:data:`ACTOR_PRECISIONS`) on ``device``.

    ``"auto"``: bfloat16 on CPUs with bfloat16 instructions (:func:`fast_bfloat16`), where the actor's matrix
    products are several times faster (the Performance page has the figures), else float32. Members, targets and
    the policy's training stay float32; the actions differ by about 2e-3.

    :param precision: the requested precision
    :param device: the ensemble's device
    :return: ``th.bfloat16`` or ``th.float32``
    """
    if precision not in ACTOR_PRECISIONS:
        raise ValueError(f"actor_precision={precision!r}: use one of {list(ACTOR_PRECISIONS)}.")
    if precision == "auto":
        return th.bfloat16 if fast_bfloat16(device) else th.float32
    return th.bfloat16 if precision == "bfloat16" else th.float32


#: Precisions of the members' passes in training (online members, and the targets of their TD targets).
MEMBER_PRECISIONS = ("float32", "bfloat16")


def member_dtype(precision: str) -> th.dtype:
    """The dtype of the members' hidden layers in :meth:`QEnsemble.train_steps` for ``precision``
    (:data:`MEMBER_PRECISIONS`).

    ``"bfloat16"`` runs the hidden layers' products in bfloat16 (autocast) and the output layer in float32; weights,
    gradients' accumulation, Adam and the targets' Polyak step stay float32, and so does the scoring of candidates
    (a small share of the ensemble's arithmetic, and the disagreement is a difference of values). The authors
    trained in float32, the default.

    :param precision: the requested precision
    :return: ``th.bfloat16`` or ``th.float32``
    """
    if precision not in MEMBER_PRECISIONS:
        raise ValueError(f"member_precision={precision!r}: use one of {list(MEMBER_PRECISIONS)}.")
    return th.bfloat16 if precision == "bfloat16" else th.float32


#: How the members' weights start: ``"xavier"`` as the authors' value ensemble (Glorot-uniform weights, zero
#: biases: TensorFlow's dense layers with the Xavier initialiser), ``"torch"`` as PyTorch's ``nn.Linear``.
MEMBER_INITS = ("xavier", "torch")
#: When the targets move towards the online members: ``"cycle"`` once per training cycle (rollout), after all
#: of its updates, as the authors' code (``baselines/her/vds.py`` of https://github.com/zzyunzhi/vds: the
#: cycle's ensemble updates, then one target update); ``"update"`` after every update, as SB3's own ``polyak_update``.
TARGET_UPDATES = ("cycle", "update")
#: Where the members' observation inputs are normalised: ``"own"``, the ensemble's own running statistics of the
#: real transitions it trains on, as the authors' value ensemble; ``"policy"``, the actor's features.
NORMALIZERS = ("own", "policy")


class BatchedLinear(nn.Module):
    """K independent linear layers applied with one batched matrix product.

    :param ensemble_size: K
    :param in_features: input size
    :param out_features: output size
    :param init: how the weights start, one of :data:`MEMBER_INITS`
    """

    def __init__(self, ensemble_size: int, in_features: int, out_features: int, init: str = "xavier") -> None:
        super().__init__()
        if init not in MEMBER_INITS:
            raise ValueError(f"init={init!r}: use one of {list(MEMBER_INITS)}.")
        self.weight = nn.Parameter(th.empty(ensemble_size, in_features, out_features))
        self.bias = nn.Parameter(th.empty(ensemble_size, 1, out_features))
        if init == "xavier":
            # Glorot uniform, +-sqrt(6 / (in + out)), per member; zero biases.
            bound = math.sqrt(6.0 / (in_features + out_features))
            nn.init.uniform_(self.weight, -bound, bound)
            nn.init.zeros_(self.bias)
        else:
            # Each member like its own nn.Linear: uniform in +-1/sqrt(in_features), biases alike.
            bound = 1.0 / math.sqrt(in_features)
            nn.init.uniform_(self.weight, -bound, bound)
            nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """``(K, B, in) -> (K, B, out)``."""
        return th.baddbmm(self.bias, x, self.weight)


class BatchedMLP(nn.Module):
    """K independent ReLU MLPs ``in -> hidden... -> out`` evaluated together.

    :param ensemble_size: K
    :param in_features: input size
    :param hidden_sizes: hidden layer sizes (the critic's 3 x 256 in the paper)
    :param out_features: output size
    :param init: how the weights start, one of :data:`MEMBER_INITS`
    """

    def __init__(
        self, ensemble_size: int, in_features: int, hidden_sizes: Sequence[int], out_features: int = 1, init: str = "xavier"
    ) -> None:
        super().__init__()
        sizes = [in_features, *hidden_sizes, out_features]
        layers: list[nn.Module] = []
        for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
            layers.append(BatchedLinear(ensemble_size, n_in, n_out, init))
            if i < len(sizes) - 2:
                # In place: the same numbers, gradients included (a product's backward does not need its output),
                # one (K, B, hidden) tensor fewer per layer; a train step of the authors' Fetch sizes was 4% faster.
                layers.append(nn.ReLU(inplace=True))
        self.net = nn.Sequential(*layers)
        self.ensemble_size = ensemble_size

    def forward(self, x: th.Tensor, hidden_dtype: th.dtype = th.float32) -> th.Tensor:
        """``(K, B, in)`` (or ``(B, in)``, shared by all members) ``-> (K, B, out)``.

        :param x: the inputs
        :param hidden_dtype: ``th.bfloat16`` runs the hidden layers under bfloat16 autocast and the output layer in
            float32 on their activations (:func:`member_dtype`)
        """
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.ensemble_size, -1, -1)
        if hidden_dtype == th.float32:
            return self.net(x)
        with th.autocast(x.device.type, dtype=hidden_dtype):
            hidden = self.net[:-1](x)
        return self.net[-1](hidden.float())


class QEnsemble(nn.Module):
    """K Q-functions Q_k(o, g, u), trained by clipped TD learning on the policy's deterministic actions.

    A member's input is every key of the observation (o, SB3's ``achieved_goal`` and the desired goal g, as SB3's
    ``MultiInputPolicy`` critic sees them) and the action. With ``normalizer="own"`` (the authors' value ensemble)
    the observation goes through the ensemble's own running normaliser, fed with the real transitions it trains on
    (:meth:`update_normalizer`); with ``"policy"`` through the actor's preprocessing and features extractor, so
    that any normalisation the policy applies applies here too.

    :param policy: the SB3 policy (DDPG/TD3/SAC/TQC) whose actor gives the actions (and, with ``normalizer="policy"``,
        the features)
    :param gamma: discount factor of the model
    :param ensemble_size: K (the paper uses 3)
    :param hidden_sizes: hidden sizes of every member (the authors: the critic's 3 x 256)
    :param learning_rate: Adam learning rate (the authors: 1e-3)
    :param tau: Polyak coefficient of the targets, SB3 convention (target <- (1 - tau) target + tau online): 0.05
        once per cycle (``target_update="cycle"``) is the authors' Polyak 0.95 (Appendix D); 0.05 per update is not
    :param target_update: when ``tau`` is applied, one of :data:`TARGET_UPDATES`: ``"cycle"`` once per
        :meth:`train_steps` call, after its updates (a call is one training cycle), ``"update"`` after every update
    :param init: how the members' weights start, one of :data:`MEMBER_INITS`
    :param normalizer: ``"own"`` or ``"policy"`` (see above)
    :param clip_return: clip targets and scores to ``return_range``
    :param return_range: the discounted return's range under the env's rewards
        (:func:`sb3_vds.common.rewards.env_return_range`); default ``(-1/(1-gamma), 0)``, sparse -1/0 rewards
    :param actor_precision: precision of the actor's passes for the ensemble (:func:`actor_dtype`); the resolved
        dtype is :attr:`actor_dtype`
    :param member_precision: precision of the members' hidden layers in training (:func:`member_dtype`); the
        resolved dtype is :attr:`member_dtype`
    :param n_members: the deprecated name of ``ensemble_size``
    :param clip_range: the deprecated name of ``return_range``
    """

    def __init__(
        self,
        policy: BasePolicy,
        gamma: float,
        ensemble_size: int = 3,
        hidden_sizes: Sequence[int] = (256, 256, 256),
        learning_rate: float = 1e-3,
        tau: float = 0.05,
        target_update: str = "cycle",
        init: str = "xavier",
        normalizer: str = "own",
        clip_return: bool = True,
        return_range: tuple[float, float] | None = None,
        actor_precision: str = "auto",
        member_precision: str = "float32",
        n_members: int | None = None,
        clip_range: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        if n_members is not None:  # ensemble_size has a default: the old name replaces it
            ensemble_size = renamed_argument("QEnsemble", "n_members", "ensemble_size", n_members, None)
        return_range = renamed_argument("QEnsemble", "clip_range", "return_range", clip_range, return_range)
        if target_update not in TARGET_UPDATES:
            raise ValueError(f"target_update={target_update!r}: use one of {list(TARGET_UPDATES)}.")
        if normalizer not in NORMALIZERS:
            raise ValueError(f"normalizer={normalizer!r}: use one of {list(NORMALIZERS)}.")
        actor = self._actor(policy)
        self.actor_dtype = actor_dtype(actor_precision, policy.device)
        self.member_dtype = member_dtype(member_precision)
        action_dim = int(np.prod(policy.action_space.shape))  # type: ignore[arg-type]
        self.obs_normalizer: ObsNormalizer | None = None
        if normalizer == "own":
            space = policy.observation_space
            if not isinstance(space, spaces.Dict):
                raise TypeError(f"QEnsemble needs a Dict observation space (a goal env), got {type(space).__name__}.")
            self.obs_normalizer = ObsNormalizer(space)
            self._space = space
            self._normalize_images = bool(getattr(policy, "normalize_images", True))
            self._keys = list(space.spaces)
            in_features = sum(get_flattened_obs_dim(sub) for sub in space.spaces.values()) + action_dim
        else:
            in_features = int(actor.features_extractor.features_dim) + action_dim
        self.policy = [policy]  # a list, so that the policy is not a submodule (not saved, not optimised here)
        self.gamma = gamma
        self.ensemble_size = ensemble_size
        self.hidden_sizes = tuple(hidden_sizes)
        self.tau = tau
        self.target_update = target_update
        low, high = (-1.0 / (1.0 - gamma), 0.0) if return_range is None else return_range
        #: What targets and scores are clipped to: ``return_range``, or ``(-inf, inf)`` without ``clip_return``.
        self.return_range = (float(low), float(high)) if clip_return else (-math.inf, math.inf)
        self.q_net = BatchedMLP(ensemble_size, in_features, self.hidden_sizes, init=init)
        self.q_target = BatchedMLP(ensemble_size, in_features, self.hidden_sizes, init=init)
        self.q_target.load_state_dict(self.q_net.state_dict())
        self.q_target.requires_grad_(False)
        self._online_params: list[th.Tensor] = list(self.q_net.parameters())
        self._target_params: list[th.Tensor] = list(self.q_target.parameters())
        # Fused: the same update in one kernel per step, as the stabilised policies' optimisers (policies.py).
        self.optimizer = th.optim.Adam(self.q_net.parameters(), lr=learning_rate, fused=True)
        self.to(policy.device)
        self._frozen: list[BasePolicy] = []  # the policy's copy for the worker, in a list as self.policy
        self._worker: EnsembleWorker | None = None  # the worker process, while one runs (train_in_background)
        self._pending = 0
        self._finished_losses: list[float] = []
        self._finished_seconds = 0.0

    @staticmethod
    def _actor(policy: BasePolicy) -> Any:
        actor = getattr(policy, "actor", None)
        if actor is None or not hasattr(actor, "features_extractor"):
            raise TypeError(
                f"{type(policy).__name__} has no actor with a features extractor: VDS supports DDPG, TD3, SAC (SB3) and TQC "
                "(sb3-contrib)."
            )
        return actor

    def spare_core(self) -> bool:
        """Whether a worker process may run on a CPU core that the policy's torch thread leaves free (the
        ensemble's updates can then run beside the policy's training at no cost to it): a CPU ensemble on Linux
        (the worker is forked, sharing the ensemble's memory), torch on one thread (the worker's own count, so
        that its numbers are those of the updates in the loop), at least two cores."""
        if self.device.type != "cpu" or not can_fork() or th.get_num_threads() != 1:
            return False
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return cores > 1

    @property
    def device(self) -> th.device:
        """Device of the ensemble's parameters."""
        return next(self.q_net.parameters()).device

    @th.no_grad()
    def features(self, observations: dict[str, th.Tensor], policy: BasePolicy | None = None) -> th.Tensor:
        """The members' observation inputs: normalised by the ensemble's own statistics, or as the actor sees them.

        :param observations: a batch of Dict observations as tensors, each key ``(B, ...)``
        :param policy: the policy whose actor to use with ``normalizer="policy"`` (default: the model's)
        :return: features ``(B, F)``
        """
        if self.obs_normalizer is not None:
            normalizer = self.obs_normalizer
            inputs = self._preprocessed(observations)
            return th.cat([normalizer.normalize(key, inputs[key]) for key in self._keys], dim=1)
        actor = self._actor(self.policy[0] if policy is None else policy)
        return actor.extract_features(observations, actor.features_extractor).float()

    @th.no_grad()
    def update_normalizer(self, observations: dict[str, np.ndarray]) -> None:
        """Add real observations to the ensemble's own normaliser (nothing with ``normalizer="policy"``).

        :param observations: a batch of Dict observations as numpy arrays, each key ``(B, ...)``
        """
        if self.obs_normalizer is not None and len(next(iter(observations.values()))):
            self.wait()
            self.obs_normalizer.update(self._preprocessed(obs_as_tensor(observations, self.device)))  # type: ignore[arg-type]

    def preprocessed_keys(self) -> list[str]:
        """The observation keys whose own-normaliser inputs SB3's preprocessing changes beyond a cast to float
        (Discrete and MultiDiscrete keys one-hot, images scaled); [] with ``normalizer="policy"``."""
        if self.obs_normalizer is None:
            return []
        return [
            key
            for key, space in self._space.spaces.items()
            if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete))
            or (self._normalize_images and is_image_space(space, check_channels=False))
        ]

    def _preprocessed(self, observations: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        """The observations as SB3's preprocessing gives them to a policy (one-hot Discrete and MultiDiscrete keys,
        images scaled to [0, 1]), so that the own normaliser's statistics have one entry per input feature."""
        return preprocess_obs(observations, self._space, normalize_images=self._normalize_images)  # type: ignore[return-value]

    @th.no_grad()
    def policy_inputs(
        self, observations: dict[str, th.Tensor], policy: BasePolicy | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """Features of the observations as the actor sees them, and the policy's deterministic actions.

        :param observations: a batch of dict observations (tensors on the policy's device)
        :param policy: the policy to use (default: the model's)
        :return: features ``(B, F)`` and actions ``(B, A)`` in the buffer's [-1, 1] scale
        """
        policy = self.policy[0] if policy is None else policy
        # Autocast runs the actor's layers in bfloat16 (actor_dtype) and leaves its normalisation in float32.
        with th.autocast(policy.device.type, dtype=th.bfloat16, enabled=self.actor_dtype == th.bfloat16):
            actions = deterministic_actions(policy, observations)
        return self.features(observations, policy), actions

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
        :return: ``(K, B)`` member values clipped to :attr:`return_range`
        """
        self.wait()
        obs = obs_as_tensor(observations, self.device)  # type: ignore[arg-type]
        features, actions = self.policy_inputs(obs)  # type: ignore[arg-type]
        return self.q_values(features, actions).clamp(*self.return_range)

    def disagreement(self, observations: dict[str, np.ndarray]) -> th.Tensor:
        """delta(s0, g): std over members of clip(Q_k(s0, g, pi(s0, g))), per row of ``observations``.

        :param observations: dict of numpy arrays, one row per (start state, candidate goal)
        :return: ``(B,)`` standard deviations
        """
        return self.clipped_values(observations).std(dim=0, correction=0)

    def train_step(self, batch: DictReplayBufferSamples, policy: BasePolicy | None = None) -> float:
        """One gradient step of every member on its own slice of ``batch``, then the targets' update (a cycle of one).

        :param batch: ``K * B`` transitions (already shuffled), member k takes rows ``k*B .. (k+1)*B - 1``
        :param policy: the policy whose actions the targets bootstrap with (default: the model's)
        :return: the mean over members of their TD losses
        """
        return self.train_steps(batch, 1, policy)[0][0]

    def train_steps(
        self, batches: DictReplayBufferSamples, n_steps: int, policy: BasePolicy | None = None
    ) -> tuple[list[float], float]:
        """One training cycle: a gradient step of every member on each of ``n_steps`` batches concatenated in
        ``batches``, in turn; the targets move once at the end (``target_update="cycle"``) or after every step.

        The actor is the same for all of them, so the features and the next actions of all batches come from
        passes of :attr:`PASS_ROWS` rows (row by row the same numbers as batch by batch); only the members'
        updates are sequential.

        :param batches: ``n_steps * K * B`` transitions, batch i at rows ``i*K*B .. (i+1)*K*B - 1``
            (:func:`sb3_vds.common.buffers.draw_ensemble_batches`)
        :param n_steps: how many batches (gradient steps)
        :param policy: the policy whose actions the targets bootstrap with (default: the model's)
        :return: each step's loss, and the seconds they took
        """
        start = time.perf_counter()
        rows = batches.actions.shape[0] // n_steps
        n = rows // self.ensemble_size
        if n == 0:
            raise ValueError(f"A batch of {rows} transitions cannot be split among {self.ensemble_size} members.")
        # The stored actions are the ones taken; only the next observations need the policy's action.
        features = self._in_chunks(lambda obs: self.features(obs, policy), batches.observations)
        next_features, next_actions = self._in_chunks(lambda obs: self.policy_inputs(obs, policy), batches.next_observations)
        # Every step's member inputs at once, so that the steps only slice them (row by row q_values' concatenation).
        inputs = th.cat([features, batches.actions.float().reshape(len(batches.actions), -1)], dim=-1)
        next_inputs = th.cat([next_features, next_actions], dim=-1)
        rewards, not_done = batches.rewards.reshape(-1), 1.0 - batches.dones.reshape(-1)
        discounts = None if batches.discounts is None else batches.discounts.reshape(-1)

        def per_member(x: th.Tensor, step: int) -> th.Tensor:
            return x[step * rows : step * rows + n * self.ensemble_size].reshape(self.ensemble_size, n, *x.shape[1:])

        losses = []
        for step in range(n_steps):
            with th.no_grad():
                next_q = self.q_target(per_member(next_inputs, step), self.member_dtype).squeeze(-1)
                gamma = self.gamma if discounts is None else per_member(discounts, step)
                # Clipped TD target, as the original HER's critic's: clip(r + gamma Q'(o', g, pi(o', g)), -1/(1-gamma), 0)
                targets = (per_member(rewards, step) + per_member(not_done, step) * gamma * next_q).clamp(*self.return_range)
            q = self.q_net(per_member(inputs, step), self.member_dtype).squeeze(-1)
            # Sum over members of each member's mean squared error: each member's gradient is its own loss's.
            loss = ((q - targets) ** 2).mean(dim=1).sum()
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            if self.target_update == "update":
                self.update_targets()
            losses.append(float(loss.item()) / self.ensemble_size)
        if self.target_update == "cycle":
            # The authors' schedule: all of a cycle's updates against the same targets, then one Polyak step.
            self.update_targets()
        return losses, time.perf_counter() - start

    @th.no_grad()
    def update_targets(self) -> None:
        """target <- (1 - tau) target + tau online, for every member (SB3's ``polyak_update``, as two multi-tensor
        operations: the same arithmetic, fewer dispatches)."""
        th._foreach_mul_(self._target_params, 1.0 - self.tau)
        th._foreach_add_(self._target_params, self._online_params, alpha=self.tau)

    #: Rows per pass of the actor over a set of batches: two to three batches of 768 were fastest here (3.6 ms an
    #: update against 4.6 in one pass over 20 batches, whose activations outgrow the cache).
    PASS_ROWS = 2_048

    def _in_chunks(self, compute: Callable[[dict[str, th.Tensor]], Any], observations: dict[str, th.Tensor]) -> Any:
        total = len(next(iter(observations.values())))
        parts = [
            compute({key: value[start : start + self.PASS_ROWS] for key, value in observations.items()})
            for start in range(0, total, self.PASS_ROWS)
        ]
        if isinstance(parts[0], tuple):
            return tuple(th.cat(items) if len(parts) > 1 else items[0] for items in zip(*parts, strict=True))
        return th.cat(parts) if len(parts) > 1 else parts[0]

    def train_in_background(self, gather: Callable[[], DictReplayBufferSamples], n_steps: int) -> None:
        """Start :meth:`train_steps` in the worker process, bootstrapping with a copy of the policy as it is now;
        :meth:`wait` (called by every reader of the ensemble) waits for it.

        Started right before the policy's training, it runs beside it: the actor it uses is frozen here, the
        batches are gathered here, so the result is that of running the steps first, bit for bit. The worker is
        forked at the first call and shares the ensemble's weights, targets and optimiser state, and the frozen
        actor, with this process; :meth:`close` ends it. It trains on one torch thread: bit for bit the numbers
        of the loop where this process uses one too (:meth:`spare_core`).

        :param gather: returns the ``n_steps`` batches already drawn (:func:`sb3_vds.common.buffers.draw_ensemble_batches`)
        :param n_steps: how many batches
        """
        self.wait()
        start = time.perf_counter()
        policy = self.policy[0]
        if not self._frozen:
            # Copied once (any SB3 policy class), refreshed from the actor's state at every call.
            frozen = copy.deepcopy(policy)
            frozen.set_training_mode(False)
            frozen.requires_grad_(False)
            self._frozen.append(frozen)
        frozen = self._frozen[0]
        # Into the frozen copy's own tensors (shared with the worker, which is idle until the send below).
        self._actor(frozen).load_state_dict(self._actor(policy).state_dict())
        if self._worker is None:
            self._worker = EnsembleWorker(self, frozen)
        self._worker.submit(gather(), n_steps)
        self._pending += 1
        self._finished_seconds += time.perf_counter() - start

    def wait(self) -> None:
        """Wait for the updates :meth:`train_in_background` started; :meth:`collect` returns their losses."""
        while self._pending:
            assert self._worker is not None
            try:
                losses, seconds = self._worker.result()
            except RuntimeError:
                self._pending = 0
                self._stop_worker()
                raise
            self._pending -= 1
            self._finished_losses.extend(losses)
            self._finished_seconds += seconds

    def close(self) -> None:
        """Wait for the background updates and end the worker process; a later :meth:`train_in_background`
        starts another. Their losses stay for :meth:`collect`."""
        try:
            self.wait()
        finally:
            self._stop_worker()

    def _stop_worker(self) -> None:
        if self._worker is not None:
            self._worker.stop()
            self._worker = None

    def collect(self) -> tuple[list[float], float]:
        """Wait for the background updates; their losses and seconds since the last call."""
        self.wait()
        losses, seconds = self._finished_losses, self._finished_seconds
        self._finished_losses, self._finished_seconds = [], 0.0
        return losses, seconds
