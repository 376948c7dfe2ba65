"""sb3-contrib integration: TQC with the original HER's stabilisers (``pip install 'sb3_vds[contrib]'``)."""

from __future__ import annotations

from typing import Any

from gymnasium import spaces
from sb3_contrib.tqc.policies import TQCPolicy

from sb3_vds.policies import HerStabilizersMixin, init_sac_like_policy


class HerTQCPolicy(HerStabilizersMixin, TQCPolicy):
    """TQC ``MultiInputPolicy`` with normalisation, action L2 penalty and target (quantile) clipping.

    :param observation_space: observation space (Dict)
    :param action_space: action space
    :param lr_schedule: learning-rate schedule
    :param normalize: normalise observations and goals inside the networks
    :param action_l2: coefficient of the L2 penalty on the squashed mean action
    :param target_q_clip: ``(low, high)`` clip of the target quantiles; None: off
    :param kwargs: the rest of ``TQCPolicy``'s arguments
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Any,
        normalize: bool = True,
        action_l2: float = 0.0,
        target_q_clip: tuple[float, float] | None = None,
        features_extractor_class: Any = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        init_sac_like_policy(
            self,
            TQCPolicy,
            observation_space,
            action_space,
            lr_schedule,
            normalize,
            action_l2,
            target_q_clip,
            features_extractor_class,
            features_extractor_kwargs,
            kwargs,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return self._her_constructor_parameters(super()._get_constructor_parameters())


__all__ = ["HerTQCPolicy"]
