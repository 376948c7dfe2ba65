"""Policies with the original HER's stabilisers, for SB3's DDPG/TD3/SAC and sb3-contrib's TQC.

OpenAI baselines' HER, on which the paper's numbers rest, differs from SB3's DDPG in ways that decide
whether learning works (Appendix D: "all hyperparameters inherit from the official implementation of HER").
These policies add them without touching SB3's training loops:

- observation and goal normalisation inside the networks (:mod:`sb3_vds.common.normalization`), the statistics
  updated from every actor-training batch (HER-relabelled goals included) and shared by actor, critic and
  their targets (and so by the VDS ensemble, which sees what the actor sees);
- an action L2 penalty ``action_l2 * mean(a^2)`` on the actor's output before scaling to the action range,
  added to the actor's gradient at that output (the logged ``train/actor_loss`` does not include it);
- target Q-values clipped to ``return_range`` (``[-1/(1-gamma), 0]`` for sparse -1/0 rewards; the original's
  ``clip_return``); for
  DDPG/TD3 this equals clipping the TD target, SAC/TQC add their entropy term after the clip;
- for DDPG/TD3, the original exploration: with probability ``exploration_eps`` a uniformly random action,
  else the policy's action plus Gaussian noise of ``exploration_sigma`` times the action range, clipped.
  Only ``predict(..., deterministic=False)`` explores, as SB3 does for rollouts.

Randomness comes from torch's generator, which SB3 seeds from the model's seed.
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import TD3Policy
from torch import nn

from sb3_vds._deprecation import renamed_argument
from sb3_vds.common.normalization import NormalizedCombinedExtractor, ObsNormalizer


class HerStabilizersMixin:
    """Normalisation, action L2 penalty and target clipping, installed as hooks once the networks exist.

    Combined with an SB3 policy class (``class P(HerStabilizersMixin, TD3Policy)``); its constructor takes
    the three options below on top of the policy's own arguments.

    :param observation_space: observation space (Dict)
    :param action_space: action space
    :param lr_schedule: learning-rate schedule
    :param normalize: normalise observations and goals inside the networks
    :param action_l2: coefficient of the action L2 penalty (original: 1.0)
    :param return_range: ``(low, high)`` range of discounted returns that target Q-values are clipped to, e.g.
        ``(-1 / (1 - gamma), 0)`` (:func:`~sb3_vds.common.rewards.env_return_range`); None: no clip
    :param features_extractor_class: the features extractor with ``normalize=False`` (default: SB3's); with
        ``normalize=True`` the policy uses its own ``NormalizedCombinedExtractor`` and refuses another class
    :param features_extractor_kwargs: keyword arguments of the features extractor
    :param kwargs: the rest of the SB3 policy's arguments (``net_arch``, ``activation_fn``, ...); ``target_q_clip``,
        ``return_range``'s deprecated name, too
    """

    #: Whether the actor's ``mu`` outputs the pre-tanh mean (SAC, TQC) rather than the action (DDPG, TD3).
    squashed_mu: bool = False

    # Provided by the SB3 policy class the mixin is combined with.
    actor: Any
    critic_target: Any
    observation_space: Any

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Any,
        normalize: bool = True,
        action_l2: float = 0.0,
        return_range: tuple[float, float] | None = None,
        features_extractor_class: Any = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if "target_q_clip" in kwargs:  # 0.5's name; a model saved by 0.5 has it in its policy_kwargs
            return_range = renamed_argument(
                type(self).__name__, "target_q_clip", "return_range", kwargs.pop("target_q_clip"), return_range
            )
        if action_l2 < 0:
            raise ValueError(f"action_l2 must be >= 0, got {action_l2}.")
        self.normalize = normalize
        self.action_l2 = action_l2
        self.return_range = None if return_range is None else (float(return_range[0]), float(return_range[1]))
        if normalize:
            if not isinstance(observation_space, spaces.Dict):
                raise TypeError("normalize=True needs Dict observations (a goal-conditioned env).")
            if features_extractor_class not in (None, NormalizedCombinedExtractor):
                raise ValueError(
                    f"features_extractor_class={getattr(features_extractor_class, '__name__', features_extractor_class)} "
                    "would replace the normalising extractor of normalize=True: pass normalize=False to use it."
                )
            features_extractor_class = NormalizedCombinedExtractor
            # One statistics module for every network (actor, critic, targets), as baselines' HER had one
            # o/g normaliser.
            features_extractor_kwargs = {**(features_extractor_kwargs or {}), "normalizer": ObsNormalizer(observation_space)}
        elif features_extractor_class is None:
            features_extractor_class = CombinedExtractor if isinstance(observation_space, spaces.Dict) else FlattenExtractor
        if kwargs.get("optimizer_class", th.optim.Adam) is th.optim.Adam:
            # The same Adam update in one fused kernel per step (float rounding apart): on 2 CPU cores about a
            # third of the single-tensor loop's time for 3 x 256 nets (benchmarks/RESULTS.md, "steps per second").
            kwargs["optimizer_kwargs"] = {"fused": True, **(kwargs.get("optimizer_kwargs") or {})}
        super().__init__(  # type: ignore[call-arg]
            observation_space,
            action_space,
            lr_schedule,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            **kwargs,
        )
        extractor = getattr(self.actor, "features_extractor", None)
        if isinstance(extractor, NormalizedCombinedExtractor):
            extractor.register_forward_pre_hook(self._update_normalizer)
        if self.action_l2 > 0:
            self.actor.mu.register_forward_hook(self._add_action_l2)
        if self.return_range is not None:
            self.critic_target.register_forward_hook(self._clip_target_q)

    @property
    def obs_normalizer(self) -> ObsNormalizer | None:
        """The shared normalisation statistics (None when ``normalize=False``)."""
        extractor = getattr(self.actor, "features_extractor", None)
        return extractor.normalizer if isinstance(extractor, NormalizedCombinedExtractor) else None

    def _update_normalizer(self, module: nn.Module, args: tuple[Any, ...]) -> None:
        # The actor extracts features with gradients, in training mode, only for its own loss: once per actor
        # update (every gradient step for DDPG/SAC/TQC, every policy_delay-th for TD3), on the (relabelled)
        # batch the networks are trained on.
        if module.training and th.is_grad_enabled():
            module.normalizer.update(args[0])  # type: ignore[union-attr,operator]

    def _add_action_l2(self, module: nn.Module, args: tuple[Any, ...], output: th.Tensor) -> None:
        if not output.requires_grad:
            return
        coef, squashed, count = self.action_l2, self.squashed_mu, output.numel()
        # The hook holds a detached view, never ``output`` itself: a closure over the tensor it is registered on is a
        # reference cycle through C++ that Python's collector cannot break, and it would keep every actor update's
        # output alive, the run's memory growing with its steps.
        values = output.detach()

        def add_penalty_gradient(grad: th.Tensor) -> th.Tensor:
            # d/d(out) of coef * mean(a^2): a = out for DDPG/TD3 (tanh inside mu), a = tanh(out) for SAC/TQC.
            if squashed:
                action = th.tanh(values)
                return grad + coef * 2.0 * action * (1.0 - action**2) / count
            return grad + coef * 2.0 * values / count

        output.register_hook(add_penalty_gradient)

    def _clip_target_q(self, module: nn.Module, args: tuple[Any, ...], output: Any) -> Any:
        low, high = self.return_range  # type: ignore[misc]
        if isinstance(output, tuple):
            return tuple(q.clamp(low, high) for q in output)
        return output.clamp(low, high)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data: dict[str, Any] = super()._get_constructor_parameters()  # type: ignore[misc]
        if self.normalize:
            # Rebuilt by __init__ (the statistics themselves are in the state dict).
            data["features_extractor_class"] = None
            data["features_extractor_kwargs"] = {
                k: v for k, v in (data.get("features_extractor_kwargs") or {}).items() if k != "normalizer"
            }
        data.update(normalize=self.normalize, action_l2=self.action_l2, return_range=self.return_range)
        return data


class HerTD3Policy(HerStabilizersMixin, TD3Policy):
    """TD3/DDPG ``MultiInputPolicy`` with the original HER's stabilisers (see the module docstring).

    :param observation_space: observation space (Dict)
    :param action_space: action space
    :param lr_schedule: learning-rate schedule
    :param exploration_eps: probability of a uniformly random exploration action (original: 0.3)
    :param exploration_sigma: std of the Gaussian exploration noise, fraction of the action range (original: 0.2)
    :param kwargs: ``normalize``, ``action_l2``, ``return_range`` (:class:`HerStabilizersMixin`) and the rest
        of ``TD3Policy``'s arguments
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Any,
        exploration_eps: float = 0.0,
        exploration_sigma: float = 0.0,
        **kwargs: Any,
    ) -> None:
        if not 0.0 <= exploration_eps <= 1.0 or exploration_sigma < 0:
            raise ValueError("Need 0 <= exploration_eps <= 1 and exploration_sigma >= 0.")
        self.exploration_eps = exploration_eps
        self.exploration_sigma = exploration_sigma
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        actions = self.actor(observation)
        if deterministic or (self.exploration_eps == 0 and self.exploration_sigma == 0):
            return actions
        # Scaled action space: [-1, 1] is the action range, so max_action is 1 here.
        noisy = (actions + self.exploration_sigma * th.randn_like(actions)).clamp(-1.0, 1.0)
        random_actions = th.rand_like(actions) * 2.0 - 1.0
        take_random = th.rand(actions.shape[0], 1, device=actions.device) < self.exploration_eps
        return th.where(take_random, random_actions, noisy)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(exploration_eps=self.exploration_eps, exploration_sigma=self.exploration_sigma)
        return data


class HerSACPolicy(HerStabilizersMixin, SACPolicy):
    """SAC ``MultiInputPolicy`` with normalisation, action L2 penalty (on the squashed mean action) and target
    clipping; no epsilon-random exploration: SAC explores through its own stochastic policy.

    :param observation_space: observation space (Dict)
    :param action_space: action space
    :param lr_schedule: learning-rate schedule
    :param kwargs: ``normalize``, ``action_l2``, ``return_range`` (:class:`HerStabilizersMixin`) and the rest
        of ``SACPolicy``'s arguments
    """

    squashed_mu = True
