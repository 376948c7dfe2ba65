"""Candidate goals and goal setting for panda-gym's goal tasks (``pip install 'sb3_vds[panda]'``).

panda-gym 3.x keeps an episode's goal in ``env.unwrapped.task.goal``, drawn by the task's ``_sample_goal()``
inside ``task.reset()``, and shows it in the simulation as a ghost body (``target``; Stack has ``target1``
and ``target2``). :func:`panda_goals` re-implements each task's ``_sample_goal`` vectorised (panda-gym 3.0.7;
the tests check it against the task's own draws), and :func:`set_panda_goal` sets ``task.goal`` and moves
the ghost bodies as ``task.reset()`` does. Nothing here imports panda_gym.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

_IDENTITY_QUATERNION = np.array([0.0, 0.0, 0.0, 1.0])


def _task(env: gym.Env) -> Any:
    unwrapped: Any = env.unwrapped
    task = getattr(unwrapped, "task", None)
    if task is None or not type(task).__module__.startswith("panda_gym."):
        return None
    return task


def _reach(task: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(task.goal_range_low, task.goal_range_high, size=(n, 3))


def _on_table(task: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Push and Slide: the object's centre height plus uniform noise."""
    return np.array([0.0, 0.0, task.object_size / 2]) + rng.uniform(task.goal_range_low, task.goal_range_high, size=(n, 3))


def _pick_and_place(task: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    noise = rng.uniform(task.goal_range_low, task.goal_range_high, size=(n, 3))
    noise[rng.uniform(size=n) < 0.3, 2] = 0.0  # 30% of the goals on the table
    return np.array([0.0, 0.0, task.object_size / 2]) + noise


def _stack(task: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    noise = rng.uniform(task.goal_range_low, task.goal_range_high, size=(n, 3))
    size = task.object_size
    lower, upper = np.array([0.0, 0.0, size / 2]), np.array([0.0, 0.0, 3 * size / 2])
    return np.concatenate([noise + lower, noise + upper], axis=1)


def _flip(task: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    # scipy's Rotation.random(): a uniform rotation, as a quaternion (x, y, z, w) uniform on the 3-sphere.
    quaternions = rng.standard_normal((n, 4))
    return quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)


#: The vectorised ``_sample_goal`` of each panda-gym task class.
PANDA_GOAL_SAMPLERS: dict[str, Callable[[Any, int, np.random.Generator], np.ndarray]] = {
    "Reach": _reach,
    "Push": _on_table,
    "Slide": _on_table,
    "PickAndPlace": _pick_and_place,
    "Stack": _stack,
    "Flip": _flip,
}


def is_panda_task_env(env: gym.Env) -> bool:
    """Whether ``env`` is one of panda-gym's goal tasks with a vectorised proposer here.

    :param env: an environment, wrapped or not
    :return: True for panda-gym's Reach, Push, Slide, PickAndPlace, Stack and Flip
    """
    task = _task(env)
    return task is not None and type(task).__name__ in PANDA_GOAL_SAMPLERS


def panda_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` goals as the task's ``_sample_goal`` does, in one vectorised call.

    :param env: the unwrapped panda-gym env (``RobotTaskEnv``)
    :param n: number of candidates
    :param rng: the generator to draw from (the task's ``np_random`` is untouched)
    :return: goals ``(n, goal_dim)``
    """
    return PANDA_GOAL_SAMPLERS[type(env.task).__name__](env.task, n, rng)


def set_panda_goal(env: Any, goal: np.ndarray) -> None:
    """Set ``task.goal`` and move the ghost target bodies as ``task.reset()`` does.

    :param env: the unwrapped panda-gym env
    :param goal: the goal ``(goal_dim,)``
    """
    task = env.task
    task.goal = np.array(goal, dtype=np.float64).reshape(np.shape(task.goal))
    name = type(task).__name__
    if name == "Stack":
        task.sim.set_base_pose("target1", task.goal[:3], _IDENTITY_QUATERNION)
        task.sim.set_base_pose("target2", task.goal[3:], _IDENTITY_QUATERNION)
    elif name == "Flip":
        task.sim.set_base_pose("target", np.array([0.0, 0.0, 3 * task.object_size / 2]), task.goal)
    else:
        task.sim.set_base_pose("target", task.goal, _IDENTITY_QUATERNION)
