"""Where SB3's off-policy loop collects, trains and stops, as a curriculum and a run need to know it.

``OffPolicyAlgorithm.learn`` alternates rollouts (``train_freq`` steps per env, or episodes) with training
phases; it trains, and stops, only at a rollout's end. :func:`rollout_ends` tells a callback's ``on_step``
whether training follows the step, :func:`training_cycle` how many env steps a rollout has, and
:func:`cover_first_episodes` keeps ``HerReplayBuffer`` from being asked for samples before any episode ended.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import should_collect_more_steps
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer


def rollout_ends(sb3_locals: dict[str, Any]) -> bool:
    """Whether the step a callback's ``on_step`` sees is the last of SB3's rollout (training follows it).

    :param sb3_locals: ``BaseCallback.locals`` inside ``OffPolicyAlgorithm.collect_rollouts``
    :return: True when SB3 collects no more steps in this rollout
    """
    episodes = int(sb3_locals["num_collected_episodes"]) + int(np.sum(sb3_locals["dones"]))
    return not should_collect_more_steps(sb3_locals["train_freq"], int(sb3_locals["num_collected_steps"]), episodes)


def training_cycle(model: OffPolicyAlgorithm) -> int | None:
    """Env steps (summed over envs) between two of SB3's training phases, or None where episodes set it.

    SB3's ``learn`` trains, and stops, only at the end of a rollout, so a run trains a whole number of cycles.

    :param model: an off-policy model with its env set
    :return: ``train_freq`` (in steps) times the number of envs
    """
    env = model.get_env()
    train_freq = model.train_freq
    if not isinstance(train_freq, TrainFreq) or train_freq.unit != TrainFrequencyUnit.STEP:
        return None
    return int(train_freq.frequency) * (1 if env is None else env.num_envs)


def cover_first_episodes(model: OffPolicyAlgorithm) -> int:
    """Raise ``model.learning_starts`` to one full episode per env where HER would otherwise fail.

    ``HerReplayBuffer`` samples only from finished episodes: SB3 raises "Unable to sample before the end of the
    first episode" when its first training phase (the first rollout end past ``learning_starts``) comes
    before the envs' first episodes end (e.g. the usual 100 against PointMaze's 300 steps x 2 envs). That
    model would crash anyway, so it gets ``T * n_envs`` instead, with a warning that names it; a model whose
    first training phase already comes after the first episodes is left as it is.

    :param model: an off-policy model with its env set
    :return: the model's ``learning_starts`` afterwards
    """
    env = model.get_env()
    cycle = training_cycle(model)
    if not isinstance(model.replay_buffer, HerReplayBuffer) or env is None or cycle is None:
        return model.learning_starts  # trained per episode: only after episodes end
    limit = getattr(env.get_attr("spec", indices=[0])[0], "max_episode_steps", None)
    needed = 0 if limit is None else int(limit) * env.num_envs
    first_training = (model.learning_starts // cycle + 1) * cycle
    if first_training < needed:
        warnings.warn(
            f"learning_starts={model.learning_starts} starts training at step {first_training}, before the first "
            f"episodes end ({limit} steps x {env.num_envs} envs), where SB3's HerReplayBuffer cannot sample: using "
            f"learning_starts={needed}. Pass learning_starts={needed} (or more) to silence this.",
            stacklevel=3,
        )
        model.learning_starts = needed
    return model.learning_starts
