"""Observation and goal normalisation as OpenAI baselines' HER did it, inside the networks.

Running mean and standard deviation of every dict key over the observations the networks are trained
on (goals relabelled by HER included); raw values are clipped to +-200, normalised values to +-5. SB3's
``VecNormalize`` normalises before the replay buffer, so relabelled goals would mix raw and normalised
scales; here the buffer keeps raw values and the statistics live in the policy (saved with it).
"""

from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

#: OpenAI baselines HER defaults: clip_obs, norm_clip and norm_eps.
CLIP_OBS = 200.0
CLIP_NORMALIZED = 5.0
NORM_EPS = 1e-2


class RunningMeanStd(nn.Module):
    """Running mean/std of a flat vector from sums and squared sums (baselines' ``Normalizer``).

    :param size: vector size
    :param eps: lower bound of the standard deviation
    """

    total: th.Tensor
    total_sq: th.Tensor
    count: th.Tensor
    mean: th.Tensor
    std: th.Tensor

    def __init__(self, size: int, eps: float = NORM_EPS) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("total", th.zeros(size, dtype=th.float64))
        self.register_buffer("total_sq", th.zeros(size, dtype=th.float64))
        self.register_buffer("count", th.zeros((), dtype=th.float64))
        self.register_buffer("mean", th.zeros(size))
        self.register_buffer("std", th.ones(size))

    @th.no_grad()
    def update(self, values: th.Tensor) -> None:
        """Add a batch ``(B, size)`` to the statistics."""
        values = values.detach().double()
        self.total += values.sum(dim=0)
        self.total_sq += (values**2).sum(dim=0)
        self.count += values.shape[0]
        mean = self.total / self.count
        var = (self.total_sq / self.count - mean**2).clamp(min=self.eps**2)
        self.mean.copy_(mean)
        self.std.copy_(var.sqrt())


class ObsNormalizer(nn.Module):
    """One :class:`RunningMeanStd` per key of a Dict observation space; shared by actor, critic and targets.

    :param observation_space: the Dict observation space
    :param clip_obs: clip raw values to +-clip_obs before updating and normalising
    :param norm_clip: clip normalised values to +-norm_clip
    :param eps: lower bound of the standard deviations
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        clip_obs: float = CLIP_OBS,
        norm_clip: float = CLIP_NORMALIZED,
        eps: float = NORM_EPS,
    ) -> None:
        super().__init__()
        self.clip_obs = clip_obs
        self.norm_clip = norm_clip
        self.stats = nn.ModuleDict(
            {key: RunningMeanStd(get_flattened_obs_dim(space), eps) for key, space in observation_space.spaces.items()}
        )

    def _flat(self, key: str, value: th.Tensor) -> th.Tensor:
        return value.reshape(value.shape[0], -1).float().clamp(-self.clip_obs, self.clip_obs)

    def update(self, observations: dict[str, th.Tensor]) -> None:
        """Add a batch of (preprocessed) observations to the statistics."""
        for key, module in self.stats.items():
            stats: RunningMeanStd = module  # type: ignore[assignment]
            stats.update(self._flat(key, observations[key]))

    def normalize(self, key: str, value: th.Tensor) -> th.Tensor:
        """``clip((clip(x, +-200) - mean) / std, +-5)``, flattened to ``(B, size)``."""
        stats: RunningMeanStd = self.stats[key]  # type: ignore[assignment]
        return ((self._flat(key, value) - stats.mean) / stats.std).clamp(-self.norm_clip, self.norm_clip)


class NormalizedCombinedExtractor(BaseFeaturesExtractor):
    """Like SB3's ``CombinedExtractor`` for vector spaces (flatten and concatenate), with normalisation.

    :param observation_space: the Dict observation space
    :param normalizer: the shared statistics; a new :class:`ObsNormalizer` if None
    """

    def __init__(self, observation_space: spaces.Dict, normalizer: ObsNormalizer | None = None) -> None:
        if not isinstance(observation_space, spaces.Dict):
            raise TypeError(
                f"NormalizedCombinedExtractor needs a Dict observation space, got {type(observation_space).__name__}."
            )
        super().__init__(
            observation_space, features_dim=sum(get_flattened_obs_dim(s) for s in observation_space.spaces.values())
        )
        self.keys = list(observation_space.spaces.keys())
        self.normalizer = normalizer if normalizer is not None else ObsNormalizer(observation_space)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:  # type: ignore[override]
        """Normalised, flattened and concatenated keys (in the space's key order)."""
        return th.cat([self.normalizer.normalize(key, observations[key]) for key in self.keys], dim=1)
