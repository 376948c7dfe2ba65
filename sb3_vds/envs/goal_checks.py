"""Checks on candidate goals before the curriculum scores them: shape, finiteness, bounds, free space."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

#: How to give an env of one's own a goal distribution (named by every error about it).
OWN_GOAL_ENV_ROUTE = (
    "give the env (or a gym wrapper around it) sample_goals(n, rng) -> goals (n, goal_dim) and set_goal(goal) methods, "
    "or pass candidate_sampler=fn(env, n, rng) -> goals (n, goal_dim) to VecGoalCurriculum "
    "(with SubprocVecEnv: make_vec_env(..., wrapper_class=sb3_vds.CurriculumGoalWrapper, "
    "wrapper_kwargs=dict(candidate_sampler=fn))); see the README's section 'Your own goal env'"
)


def check_candidates(
    goals: Any,
    n: int,
    goal_space: spaces.Space | None,
    origin: str,
    is_free: Any = None,
) -> np.ndarray:
    """Return ``goals`` as an array ``(n, goal_dim)``, or raise a ValueError naming ``origin`` and the fix.

    :param goals: what the sampler returned
    :param n: the number of candidates asked for
    :param goal_space: the env's ``desired_goal`` observation space (its shape and bounds are checked)
    :param origin: the sampler, as the message names it (e.g. ``"candidate_sampler my_sampler"``)
    :param is_free: a vectorised ``is_free(positions) -> bools`` (the sb3_vds mazes), or None
    :return: the candidates
    """
    goals = np.asarray(goals)
    shape = None if goal_space is None else tuple(goal_space.shape or ())
    goal_dim = int(np.prod(shape)) if shape else None
    if goals.ndim != 2 or goals.shape[0] != n or (goal_dim is not None and goals.shape[1] != goal_dim):
        expected = f"(n={n}, goal_dim={goal_dim})" if goal_dim is not None else f"(n={n}, goal_dim)"
        raise ValueError(
            f"The candidate sampler ({origin}) must return an array of shape {expected}, like the env's "
            f"desired_goal, got {goals.shape}: return one goal per row."
        )
    if not np.issubdtype(goals.dtype, np.number) or not np.all(np.isfinite(goals)):
        bad = int(np.sum(~np.isfinite(goals.astype(np.float64)))) if np.issubdtype(goals.dtype, np.number) else goals.size
        raise ValueError(
            f"The candidate sampler ({origin}) returned {bad} NaN/inf (or non-numeric) values: "
            "every candidate must be a finite goal from the env's goal distribution."
        )
    if isinstance(goal_space, spaces.Box):
        low = np.broadcast_to(goal_space.low, goal_space.shape).reshape(-1)
        high = np.broadcast_to(goal_space.high, goal_space.shape).reshape(-1)
        outside = np.any((goals < low) | (goals > high), axis=1)
        if np.any(outside):
            row = int(np.flatnonzero(outside)[0])
            raise ValueError(
                f"The candidate sampler ({origin}) returned {int(outside.sum())} goals outside the env's desired_goal "
                f"space [{low.tolist()}, {high.tolist()}] (first: {goals[row].tolist()}): draw goals inside it."
            )
    if is_free is not None:
        blocked = ~np.asarray(is_free(goals), dtype=bool)
        if np.any(blocked):
            row = int(np.flatnonzero(blocked)[0])
            raise ValueError(
                f"The candidate sampler ({origin}) returned {int(blocked.sum())} goals inside the maze's walls "
                f"(first: {goals[row].tolist()}): draw positions in free cells (env.is_free, env.free_mask), "
                "or leave candidate_sampler out to use the maze's own sample_goals."
            )
    return goals
