"""One-line configurations: the original HER's settings ("paper" preset) and plain SB3's, per algorithm.

``DDPG(env=env, **her_paper_kwargs("ddpg"))`` gives DDPG+HER as OpenAI baselines ran it for the paper
(reference facts, "DDPG + HER settings of the original"): 3 x 256 networks, learning rate 1e-3, batch 256,
buffer 1e6, gamma = 1 - 1/T, HER 'future' with k = 4, cycles of one episode per env followed by 40
gradient steps, Polyak 0.95 once per cycle (SB3: ``tau = 1 - 0.95 ** (1 / 40)`` after every step), and the
stabilisers of :mod:`sb3_vds.policies`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.policies import HerSACPolicy, HerTD3Policy
from sb3_vds.rewards import env_target_clip

#: Gradient steps per cycle of the original (n_batches) and its per-cycle Polyak coefficient.
GRADIENT_STEPS_PER_CYCLE = 40
POLYAK_PER_CYCLE = 0.95
#: SB3's per-step tau equivalent to one Polyak update of 0.95 per 40-step cycle.
CYCLE_EQUIVALENT_TAU = 1.0 - POLYAK_PER_CYCLE ** (1.0 / GRADIENT_STEPS_PER_CYCLE)

ALGORITHMS = ("ddpg", "td3", "sac", "tqc")


def paper_n_envs(algo: str) -> int:
    """The paper's number of parallel training envs for ``algo``.

    DDPG/TD3 ran the original HER's 2 envs per cycle; "for SAC-based methods, we run with 1 CPU and a
    single environment" (Appendix D), so SAC and TQC get 1.

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :return: the ``n_envs`` of ``make_vec_env``
    """
    algo = algo.lower()
    algorithm_class(algo)
    return 2 if algo in ("ddpg", "td3") else 1


def algorithm_class(algo: str) -> type[OffPolicyAlgorithm]:
    """The SB3 (or sb3-contrib) class of ``algo`` in :data:`ALGORITHMS`."""
    algo = algo.lower()
    if algo == "tqc":
        try:
            from sb3_contrib import TQC
        except ImportError as error:
            raise ImportError("TQC needs sb3-contrib: pip install 'sb3_vds[contrib]'.") from error
        return TQC
    classes: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"Unsupported algorithm {algo!r}: VDS supports {list(ALGORITHMS)}.")
    return classes[algo]


def _her_buffer(her: bool) -> dict[str, Any]:
    if not her:
        return {}
    return {
        "replay_buffer_class": HerReplayBuffer,
        "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"},
    }


def _check_episode_steps(max_episode_steps: int) -> None:
    if max_episode_steps < 2:
        raise ValueError(
            f"max_episode_steps={max_episode_steps}: gamma = 1 - 1/T needs an episode length T of at least 2 "
            "(pass the env's time limit, e.g. 50 for the mazes and Fetch)."
        )


def _env_episodes(env: gym.Env | VecEnv | None, max_episode_steps: int | None) -> tuple[int, int]:
    """T and the number of parallel envs: the env's time limit and ``num_envs``, or 50 and 1 without an env."""
    if env is None:
        return (50 if max_episode_steps is None else max_episode_steps), 1
    spec = env.get_attr("spec", indices=[0])[0] if isinstance(env, VecEnv) else env.spec
    limit = getattr(spec, "max_episode_steps", None)
    if max_episode_steps is None:
        if limit is None:
            raise ValueError("The env has no time limit (spec.max_episode_steps): pass max_episode_steps=T.")
        max_episode_steps = int(limit)
    elif limit is not None and int(limit) != max_episode_steps:
        raise ValueError(
            f"max_episode_steps={max_episode_steps}, but the env's episodes last {limit} steps: pass "
            f"max_episode_steps={limit} (or leave it out to take the env's)."
        )
    return max_episode_steps, (env.num_envs if isinstance(env, VecEnv) else 1)


def her_paper_kwargs(
    algo: str = "ddpg",
    max_episode_steps: int | None = None,
    her: bool = True,
    env: gym.Env | VecEnv | None = None,
) -> dict[str, Any]:
    """Constructor arguments of the original HER's configuration for ``algo``.

    DDPG/TD3 get every stabiliser (normalisation, action L2 1.0, clipped targets, epsilon-random plus
    Gaussian exploration); SAC/TQC get normalisation and clipped targets (their exploration is their own),
    with the paper's SAC sizes (learning rate 1e-3, buffer 2e6, batch 1000).

    Given the training ``env``, the settings follow it: T is its time limit, the targets are clipped to its
    rewards' return range (``(0, 1/(1-gamma))`` for the 0/1 rewards of PointMaze/AntMaze, see
    :func:`sb3_vds.rewards.reward_convention`; other than -1/0 or 0/1 sparse rewards are refused) and
    ``learning_starts`` covers one full episode per env (T x ``num_envs``).

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param max_episode_steps: T, the episode length (gamma = 1 - 1/T; one cycle is T steps per env); default:
        the env's time limit, or 50 without an env
    :param her: use ``HerReplayBuffer`` (else SB3's plain ``DictReplayBuffer``: the "no HER" ablation)
    :param env: the training env (a goal env or vec env); None: -1/0 rewards, ``learning_starts=T``
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    algo = algo.lower()
    algorithm_class(algo)
    max_episode_steps, n_envs = _env_episodes(env, max_episode_steps)
    _check_episode_steps(max_episode_steps)
    gamma = 1.0 - 1.0 / max_episode_steps
    clip = (-1.0 / (1.0 - gamma), 0.0) if env is None else env_target_clip(env, gamma)
    common: dict[str, Any] = {
        "learning_rate": 1e-3,
        "gamma": gamma,
        # One cycle: one episode per env (T vec-env steps), then 40 gradient steps.
        "train_freq": (max_episode_steps, "step"),
        "gradient_steps": GRADIENT_STEPS_PER_CYCLE,
        # HER samples only finished episodes; the first cycle fills the buffer. SB3 acts uniformly at random
        # before learning_starts, where the original explored eps-greedily from the first step: the first
        # T / n_envs steps of each env's first episode (25 of 50 with 2 envs) differ. Given the env: a whole
        # episode per env, so that HER never samples before the first episodes end, whatever train_freq.
        "learning_starts": max_episode_steps * n_envs,
        **_her_buffer(her),
    }
    if algo in ("ddpg", "td3"):
        policy_kwargs = {
            "net_arch": [256, 256, 256],
            "normalize": True,
            "action_l2": 1.0,
            "target_q_clip": clip,
            "exploration_eps": 0.3,
            "exploration_sigma": 0.2,
        }
        return {
            "policy": HerTD3Policy,
            "policy_kwargs": policy_kwargs,
            "buffer_size": 1_000_000,
            "batch_size": 256,
            "tau": CYCLE_EQUIVALENT_TAU,
            **common,
        }
    policy: Any = HerSACPolicy
    if algo == "tqc":
        from sb3_vds.contrib import HerTQCPolicy

        policy = HerTQCPolicy
    return {
        "policy": policy,
        "policy_kwargs": {"net_arch": [256, 256, 256], "normalize": True, "target_q_clip": clip},
        "buffer_size": 2_000_000,
        "batch_size": 1000,
        **common,
    }


def sb3_plain_kwargs(
    algo: str = "ddpg",
    max_episode_steps: int | None = None,
    her: bool = True,
    n_actions: int = 2,
    env: gym.Env | VecEnv | None = None,
) -> dict[str, Any]:
    """Plain SB3 with the paper's sizes and schedule but none of the original's stabilisers.

    The configuration "Measured here" in the reference facts: ``MultiInputPolicy`` 3 x 256, batch 256,
    40 gradient steps per cycle, Gaussian action noise 0.2 (DDPG/TD3), SB3's tau 0.05.

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param max_episode_steps: T
    :param her: use ``HerReplayBuffer``
    :param n_actions: action dimension (for the Gaussian noise of DDPG/TD3)
    :param env: the training env: T from its time limit, ``learning_starts`` one episode per env (as
        :func:`her_paper_kwargs`)
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    import numpy as np

    algo = algo.lower()
    algorithm_class(algo)
    max_episode_steps, n_envs = _env_episodes(env, max_episode_steps)
    _check_episode_steps(max_episode_steps)
    kwargs: dict[str, Any] = {
        "policy": "MultiInputPolicy",
        "policy_kwargs": {"net_arch": [256, 256, 256]},
        "learning_rate": 1e-3,
        "gamma": 1.0 - 1.0 / max_episode_steps,
        "buffer_size": 1_000_000,
        "batch_size": 256,
        "tau": 0.05,
        "train_freq": (max_episode_steps, "step"),
        "gradient_steps": GRADIENT_STEPS_PER_CYCLE,
        "learning_starts": max_episode_steps * n_envs,
        **_her_buffer(her),
    }
    if algo in ("ddpg", "td3"):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), 0.2 * np.ones(n_actions))
    return kwargs
