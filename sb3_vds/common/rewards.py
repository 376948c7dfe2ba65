"""The env's sparse-reward convention, the value range it implies, and the success key it reports.

The original HER clips TD targets to the discounted return's range (paper, Appendix D): ``[-1/(1-gamma), 0]``
for the -1/0 rewards of Fetch, Hand, panda-gym and the sb3_vds mazes. gymnasium-robotics' PointMaze/AntMaze
pay 0/1 instead, whose range is ``[0, 1/(1-gamma)]``; with any other reward (dense) there is no such clip.
:func:`reward_convention` tells them apart from the env itself: its ``reward_convention`` attribute if it
has one, else ``compute_reward`` probed at distances from 0 (reached) to far away.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds._deprecation import renamed_names

#: Sparse rewards -1 until the goal is reached, 0 there (Fetch, Hand, panda-gym, the sb3_vds mazes).
MINUS_ONE_ZERO = "-1/0"
#: Sparse rewards 0 until the goal is reached, 1 there (gymnasium-robotics' PointMaze/AntMaze).
ZERO_ONE = "0/1"
CONVENTIONS = (MINUS_ONE_ZERO, ZERO_ONE)
#: Success keys of ``info``, in the order they are looked up.
SUCCESS_KEYS = ("is_success", "success")
#: Offsets from the achieved goal at which ``compute_reward`` is probed.
_PROBE_SCALES = np.array([0.0, 1e-4, 1e-3, 1e-2, 0.03, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 5.0, 20.0, 100.0, 1e4])


def _env_attr(env: gym.Env | VecEnv, name: str) -> Any:
    if isinstance(env, VecEnv):
        return env.get_attr(name, indices=[0])[0] if env.has_attr(name) else None
    return env.get_wrapper_attr(name) if env.has_wrapper_attr(name) else None


def _compute_reward_function(env: gym.Env | VecEnv) -> Callable[[np.ndarray, np.ndarray, Any], Any] | None:
    if isinstance(env, VecEnv):
        if not env.has_attr("compute_reward"):
            return None
        return lambda achieved, desired, info: env.env_method("compute_reward", achieved, desired, info, indices=[0])[0]
    return env.get_wrapper_attr("compute_reward") if env.has_wrapper_attr("compute_reward") else None


def _probe_goals(space: spaces.Space | None) -> tuple[np.ndarray, np.ndarray, str]:
    """Pairs (achieved, desired) at which ``compute_reward`` is probed, the first reached (equal goals), the others
    ever farther apart: offsets along one direction for a float Box; other goals of the space for integer goals
    (a MultiBinary, Discrete or image goal).

    :param space: the ``achieved_goal`` observation space
    :return: ``achieved`` and ``desired``, each ``(n_probes, *goal_shape)`` in the space's dtype, and the probes'
        order in words (for the error that lists their rewards)
    """
    rng = np.random.default_rng(0)
    if isinstance(space, spaces.Box) and np.issubdtype(space.dtype, np.floating):
        low = np.broadcast_to(space.low, space.shape).astype(np.float64)
        high = np.broadcast_to(space.high, space.shape).astype(np.float64)
        finite = np.isfinite(low) & np.isfinite(high)
        inside = np.where(finite, low, 0.0) + np.where(finite, high - low, 0.0) * rng.uniform(size=space.shape)
        base = np.where(finite, inside, rng.standard_normal(space.shape)).reshape(-1)
        direction = rng.standard_normal(base.shape)
        direction /= np.linalg.norm(direction)
        achieved = np.repeat(base[None], len(_PROBE_SCALES), axis=0)
        desired = achieved + _PROBE_SCALES[:, None] * direction
        shape = (len(_PROBE_SCALES), *(space.shape or ()))
        return achieved.reshape(shape), desired.reshape(shape), "from the goal outwards"
    if isinstance(space, (spaces.Box, spaces.MultiBinary, spaces.Discrete, spaces.MultiDiscrete)):
        # A copy of the space draws them: the env's own space keeps its random stream.
        probe_space = copy.deepcopy(space)
        probe_space.seed(0)
        goals = np.stack([np.asarray(probe_space.sample()) for _ in range(len(_PROBE_SCALES))])
        achieved = np.repeat(goals[:1], len(goals), axis=0)
        return achieved, goals, "at the goal, then at other goals of its space"
    raise ValueError(
        f"sb3_vds cannot tell the env's reward convention: it cannot draw goals from its achieved_goal space {space}. "
        "Give the env a reward_convention attribute ('-1/0' or '0/1')."
    )


#: What a clipped TD target needs of the rewards, and what to do without it (:func:`reward_convention`'s default).
CLIP_NEEDS = (
    "a clipped target range would be wrong",
    "Turn target clipping off (VDSCallback(clip_return=False), on the command line --clip-return false; a policy's "
    "return_range=None)",
)


def reward_convention(env: gym.Env | VecEnv, needs: tuple[str, str] = CLIP_NEEDS) -> str:
    """The sparse-reward convention of ``env``: :data:`MINUS_ONE_ZERO` or :data:`ZERO_ONE`.

    :param env: a goal env (wrapped or not) or a vec env of them (env 0 is probed)
    :param needs: for the error about other rewards, ``(why the caller needs sparse rewards, what else to do)``
    :return: ``"-1/0"`` or ``"0/1"``
    :raises ValueError: for any other reward (dense rewards, other values), naming the fix
    """
    declared = _env_attr(env, "reward_convention")
    if declared is not None:
        if declared not in CONVENTIONS:
            raise ValueError(f"The env's reward_convention is {declared!r}; sb3_vds knows {list(CONVENTIONS)}.")
        return str(declared)
    compute_reward = _compute_reward_function(env)
    if compute_reward is None:
        raise ValueError(
            "sb3_vds cannot tell the env's reward convention: it has no compute_reward(). "
            "Give the env a reward_convention attribute ('-1/0' or '0/1')."
        )
    observation_space = getattr(env, "observation_space", None)
    goal_space = getattr(observation_space, "spaces", {}).get("achieved_goal")
    achieved, desired, order = _probe_goals(goal_space)
    infos = np.array([{} for _ in achieved])
    rewards = np.asarray(compute_reward(achieved, desired, infos), dtype=np.float64)
    rewards = rewards.reshape(-1) + 0.0  # -0.0 (panda-gym) is 0
    values = set(np.unique(rewards).tolist())
    # In the probes' order (a float goal's: from the goal outwards).
    in_order = list(dict.fromkeys(rewards.tolist()))
    # The probe's goals need not be valid ones (a Hand task's random quaternions score -1 even when achieved ==
    # desired), so the values alone decide: -1 only appears in -1/0 rewards, 1 only in 0/1 rewards.
    if -1.0 in values and values <= {-1.0, 0.0}:
        return MINUS_ONE_ZERO
    if 1.0 in values and values <= {0.0, 1.0}:
        return ZERO_ONE
    shown = [round(value, 4) for value in in_order[:6]]
    raise ValueError(
        f"The env's rewards are neither sparse -1/0 nor 0/1 (compute_reward gave {shown} {order}): {needs[0]}. "
        f"{needs[1]}, or give the env a reward_convention attribute ('-1/0' or '0/1') if its rewards are sparse."
    )


def return_range(convention: str, gamma: float) -> tuple[float, float]:
    """The range of discounted returns under ``convention``, which TD targets are clipped to.

    :param convention: :data:`MINUS_ONE_ZERO` or :data:`ZERO_ONE`
    :param gamma: the discount
    :return: ``(-1/(1-gamma), 0)`` for -1/0 rewards, ``(0, 1/(1-gamma))`` for 0/1 rewards
    """
    if convention == MINUS_ONE_ZERO:
        return (-1.0 / (1.0 - gamma), 0.0)
    if convention == ZERO_ONE:
        return (0.0, 1.0 / (1.0 - gamma))
    raise ValueError(f"Unknown reward convention {convention!r}; choose one of {list(CONVENTIONS)}.")


def env_return_range(env: gym.Env | VecEnv, gamma: float, needs: tuple[str, str] = CLIP_NEEDS) -> tuple[float, float]:
    """:func:`return_range` for ``env``'s own convention (see :func:`reward_convention`).

    :param env: a goal env or vec env
    :param gamma: the discount
    :param needs: for the error about other rewards, ``(why the caller needs sparse rewards, what else to do)``
    :return: the return range
    """
    return return_range(reward_convention(env, needs), gamma)


def info_success(info: dict[str, Any]) -> float:
    """Success as the env reports it: ``info["is_success"]`` (gymnasium-robotics, panda-gym) or ``info["success"]``
    (PointMaze/AntMaze); 0.0 when neither is there.

    :param info: one step's info
    :return: 1.0 or 0.0
    """
    for key in SUCCESS_KEYS:
        if key in info:
            return float(info[key])
    return 0.0


def check_return_range(clip: tuple[float, float] | None, env: gym.Env | VecEnv, gamma: float) -> None:
    """Refuse a policy's ``return_range`` that cuts off returns the env's rewards can give (e.g. ``(-T, 0)`` on 0/1 rewards).

    :param clip: the policy's ``return_range``, or None (no clipping: nothing to check)
    :param env: the training env
    :param gamma: the discount
    :raises ValueError: naming the clip that fits the env
    """
    if clip is None:
        return
    convention = reward_convention(env)
    low, high = return_range(convention, gamma)
    tolerance = 1e-6 * max(1.0, abs(low), abs(high))
    if clip[0] > low + tolerance or clip[1] < high - tolerance:
        raise ValueError(
            f"The policy clips target Q-values to {tuple(clip)}, but the env's {convention} rewards give returns "
            f"in ({low:g}, {high:g}): build the policy with return_range=({low:g}, {high:g}) "
            "(sb3_vds.her.presets.her_kwargs(algo, env=env) does), or return_range=None."
        )


#: 0.5's names of the return-range functions, with a warning until 0.7.
__getattr__ = renamed_names(
    __name__,
    {"target_clip": "return_range", "env_target_clip": "env_return_range", "check_target_clip": "check_return_range"},
    globals(),
)
