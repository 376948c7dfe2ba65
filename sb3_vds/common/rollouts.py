"""Where SB3's off-policy loop collects, trains and stops, as a curriculum and a run need to know it.

``OffPolicyAlgorithm.learn`` alternates rollouts (``train_freq`` steps per env, or episodes) with training
phases; it trains, and stops, only at a rollout's end. :func:`rollout_ends` tells a callback's ``on_step``
whether training follows the step, :func:`training_cycle` how many env steps a rollout has, and
:func:`cover_first_episodes` keeps ``HerReplayBuffer`` from being asked for samples before any episode ended
(from the env's time limit, before training), and :func:`wait_for_first_episode` does so from what the run sees
(for envs without a time limit).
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


def wait_for_first_episode(model: OffPolicyAlgorithm, warn: bool = True) -> bool:
    """At a rollout's end: postpone the training phase that follows while no episode has ended yet.

    ``HerReplayBuffer`` samples finished episodes only. Where the env has no time limit, :func:`cover_first_episodes`
    cannot know how long the first episodes last; this raises ``model.learning_starts`` to the steps done so far
    (SB3 trains only past it) as long as no env has finished an episode, with one warning.

    :param model: an off-policy model, between its rollout and its training phase
    :param warn: whether to warn when it postpones training
    :return: True once an episode has ended (the check is not needed again), False while training waits
    """
    buffer = model.replay_buffer
    if not isinstance(buffer, HerReplayBuffer):
        return True
    if np.any(buffer.ep_length > 0):
        return True
    if model.num_timesteps > model.learning_starts:
        if warn:
            warnings.warn(
                f"No episode has ended in the first {model.num_timesteps} steps, and SB3's HerReplayBuffer samples "
                "finished episodes only: training waits for the first episode to end (learning_starts raised to the "
                "steps done, step by step). Give the env a time limit (gymnasium.wrappers.TimeLimit; the CLI's "
                "--max-episode-steps T, the zoo's --env-kwargs max_episode_steps:T) or pass learning_starts of at least "
                "one episode per env.",
                stacklevel=3,
            )
        model.learning_starts = model.num_timesteps
    return False
