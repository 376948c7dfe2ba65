"""sb3-contrib integration: TQC with the original HER's stabilisers (``pip install 'sb3_vds[contrib]'``)."""

from __future__ import annotations

from sb3_contrib.tqc.policies import TQCPolicy

from sb3_vds.her.policies import HerStabilizersMixin


class HerTQCPolicy(HerStabilizersMixin, TQCPolicy):
    """TQC ``MultiInputPolicy`` with normalisation, action L2 penalty (on the squashed mean action) and
    target (quantile) clipping.

    :param observation_space: observation space (Dict)
    :param action_space: action space
    :param lr_schedule: learning-rate schedule
    :param kwargs: ``normalize``, ``action_l2``, ``return_range`` (:class:`~sb3_vds.her.policies.HerStabilizersMixin`)
        and the rest of ``TQCPolicy``'s arguments
    """

    squashed_mu = True


__all__ = ["HerTQCPolicy"]
