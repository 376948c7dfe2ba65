"""Evaluation on the environment's own goal distribution (never the curriculum's goals)."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.rewards import info_success


def evaluate_success(model: BaseAlgorithm, env: VecEnv, n_episodes: int) -> dict[str, float]:
    """Deterministic episodes on the env's own goal distribution; success is ``is_success`` at the last step
    (``success`` for envs that report that key, such as PointMaze/AntMaze).

    For mazes with unreachable cells (MazeC), ``success_rate`` counts only the episodes whose goal is
    reachable from the start and ``success_rate_all`` counts all of them; elsewhere both are equal.

    :param model: the model
    :param env: a vec env without curriculum
    :param n_episodes: number of episodes
    :return: success_rate, success_rate_all, mean_return
    """
    n_envs = env.num_envs
    quotas = np.array([(n_episodes + i) // n_envs for i in range(n_envs)])
    done_counts = np.zeros(n_envs, dtype=int)
    returns = np.zeros(n_envs)
    successes: list[float] = []
    reachable: list[bool] = []
    episode_returns: list[float] = []
    obs = env.reset()
    assert isinstance(obs, dict)
    goals = np.array(obs["desired_goal"], copy=True)
    checkers = env.get_attr("is_reachable") if env.has_attr("is_reachable") else None
    while np.any(done_counts < quotas):
        actions, _ = model.predict(obs, deterministic=True)  # type: ignore[arg-type]
        obs, rewards, dones, infos = env.step(actions)
        returns += rewards
        for i in np.flatnonzero(dones):
            if done_counts[i] < quotas[i]:
                successes.append(info_success(infos[i]))
                episode_returns.append(float(returns[i]))
                reachable.append(bool(checkers[i](goals[i])) if checkers is not None else True)
                done_counts[i] += 1
            returns[i] = 0.0
            goals[i] = obs["desired_goal"][i]  # type: ignore[index,call-overload]
    success = np.array(successes)
    mask = np.array(reachable)
    return {
        "success_rate": float(success[mask].mean()) if mask.any() else 0.0,
        "success_rate_all": float(success.mean()),
        "mean_return": float(np.mean(episode_returns)),
    }
