"""Checks on candidate goals before the curriculum scores them: shape, finiteness, bounds, free space."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

#: How to give an env of one's own a goal distribution (named by every error about it).
OWN_GOAL_ENV_ROUTE = (
    "give the env (or a gym wrapper around it) sample_goals(n, rng) -> goals (n, *goal_shape) and set_goal(goal) methods, "
    "or pass proposer=fn(env, n, rng) -> goals (n, *goal_shape) to VecGoalCurriculum "
    "(with SubprocVecEnv: make_vec_env(..., wrapper_class=sb3_vds.CurriculumGoalWrapper, "
    "wrapper_kwargs=dict(proposer=fn))); see 'Your own goal env' in the guide's goal envs page (docs/guide/goal_envs.md)"
)


def check_candidates(
    goals: Any,
    n: int,
    goal_space: spaces.Space | None,
    origin: str,
    is_free: Any = None,
) -> np.ndarray:
    """Return ``goals`` as an array ``(n, goal_dim)``, or raise a ValueError naming ``origin`` and the fix.

    :param goals: what the proposer returned
    :param n: the number of candidates asked for
    :param goal_space: the env's ``desired_goal`` observation space (its shape and bounds are checked)
    :param origin: the proposer, as the message names it (e.g. ``"proposer my_proposer"``)
    :param is_free: a vectorised ``is_free(positions) -> bools`` (the sb3_vds mazes), or None
    :return: the candidates ``(n, *goal_shape)``
    """
    goals = np.asarray(goals)
    if goals.dtype == bool:
        goals = goals.astype(np.int8)  # MultiBinary goals drawn as booleans
    shape = None if goal_space is None else tuple(goal_space.shape or ())
    goal_dim = int(np.prod(shape)) if shape is not None else None
    if shape is None:
        if goals.ndim < 2 or goals.shape[0] != n:
            raise ValueError(
                f"The proposer ({origin}) must return an array of shape (n={n}, *goal_shape), got {goals.shape}: "
                "return one goal per row."
            )
    elif goals.shape == (n, *shape) or (len(shape) != 1 and goals.shape == (n, goal_dim)):
        # One goal per row, in the env's goal shape (an image goal (n, 1, 36, 36)) or flattened (n, 1296).
        goals = goals.reshape(n, *shape)
    else:
        expected = f"(n={n}, {', '.join(map(str, shape))})" if shape else f"(n={n},)"
        flat = f" or (n={n}, {goal_dim})" if len(shape) != 1 else ""
        raise ValueError(
            f"The proposer ({origin}) must return an array of shape {expected}{flat}, one goal per row like the "
            f"env's desired_goal {goal_space}, got {goals.shape}: return one goal per row."
        )
    if not np.issubdtype(goals.dtype, np.number) or not np.all(np.isfinite(goals)):
        bad = int(np.sum(~np.isfinite(goals.astype(np.float64)))) if np.issubdtype(goals.dtype, np.number) else goals.size
        raise ValueError(
            f"The proposer ({origin}) returned {bad} NaN/inf (or non-numeric) values: "
            "every candidate must be a finite goal from the env's goal distribution."
        )
    outside = _outside(goals.reshape(n, -1), goal_space)
    if outside is not None and np.any(outside):
        row = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"The proposer ({origin}) returned {int(outside.sum())} goals outside the env's desired_goal "
            f"space {describe_space(goal_space)} (first: {describe_goal(goals[row])}): draw goals inside it."
        )
    if is_free is not None:
        blocked = ~np.asarray(is_free(goals), dtype=bool)
        if np.any(blocked):
            row = int(np.flatnonzero(blocked)[0])
            raise ValueError(
                f"The proposer ({origin}) returned {int(blocked.sum())} goals inside the maze's walls "
                f"(first: {goals[row].tolist()}): draw positions in free cells (env.is_free, env.free_mask), "
                "or leave proposer out to use the maze's own sample_goals."
            )
    return goals


def _outside(flat: np.ndarray, goal_space: spaces.Space | None) -> np.ndarray | None:
    """Per row of ``flat`` (``(n, goal_dim)``), whether it lies outside ``goal_space``; None for spaces not checked."""
    if isinstance(goal_space, spaces.Box):
        if np.issubdtype(goal_space.dtype, np.floating):
            # As the observation will hold it: float32(0.7) < 0.7, so a float64 goal on the bound is inside once cast.
            flat = flat.astype(goal_space.dtype)
        low = np.broadcast_to(goal_space.low, goal_space.shape).reshape(-1)
        high = np.broadcast_to(goal_space.high, goal_space.shape).reshape(-1)
        return np.any((flat < low) | (flat > high), axis=1)
    if isinstance(goal_space, spaces.MultiBinary):
        return np.any((flat != 0) & (flat != 1), axis=1)
    if isinstance(goal_space, (spaces.Discrete, spaces.MultiDiscrete)):
        start = np.broadcast_to(getattr(goal_space, "start", 0), goal_space.shape or ()).reshape(-1)
        nvec = np.broadcast_to(goal_space.n if isinstance(goal_space, spaces.Discrete) else goal_space.nvec, start.shape)
        return np.any((flat != np.round(flat)) | (flat < start) | (flat >= start + nvec.reshape(-1)), axis=1)
    return None


def describe_space(goal_space: spaces.Space | None) -> str:
    """A goal space as an error message shows it: a small Box by its bounds, other spaces as gymnasium prints them."""
    if isinstance(goal_space, spaces.Box) and goal_space.low.size <= 12:
        low = np.broadcast_to(goal_space.low, goal_space.shape).reshape(-1)
        high = np.broadcast_to(goal_space.high, goal_space.shape).reshape(-1)
        return f"[{low.tolist()}, {high.tolist()}]"
    return str(goal_space)


def describe_goal(goal: np.ndarray) -> str:
    """A goal as an error message shows it: in full when small, else its shape and first values."""
    flat = np.asarray(goal).reshape(-1)
    if flat.size <= 12:
        return str(flat.tolist())
    return f"shape {np.shape(goal)}, starting {flat[:6].tolist()}"
