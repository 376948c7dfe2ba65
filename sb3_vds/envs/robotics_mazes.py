"""Candidate goals and goal setting for gymnasium-robotics' PointMaze and AntMaze environments.

Every ``PointMaze_*`` and ``AntMaze_*`` id (all sizes, ``Diverse_G``/``Diverse_GR``, continuing or not) shares
gymnasium-robotics' ``maze_v4.MazeEnv`` rule for an episode's start (gymnasium-robotics 1.4.2):

1. the goal cell is drawn uniformly from ``maze.unique_goal_locations`` (cell centres), and uniform noise of
   ``position_noise_range * maze_size_scaling`` is added to each coordinate;
2. the start cell is drawn uniformly from ``maze.unique_reset_locations`` among those more than
   ``0.5 * maze_size_scaling`` from the (noisy) goal (0.5 in AntMaze v3), and noised the same way.

VDS scores candidates from the episode's start observation (paper, Section 4), so the start the env drew at
``reset()`` is kept and the candidates are drawn from the env's goal distribution *given that start*:
``p(g | start) ∝ p(g) 1[|c(start) - g| > s/2] / |A(g)|``, where ``A(g)`` is the set of reset cells the env
would accept for ``g``. Goal and start then follow the env's own joint distribution exactly (rejection
sampling, vectorised over candidates). A goal that breaks the start rule anyway (from a user's
``proposer``) makes :func:`set_robotics_maze_goal` re-draw the start by the env's own rule and
return the new start observation, which :class:`~sb3_vds.VecGoalCurriculum` writes into the observation.

Continuing tasks: with ``continuing_task=True, reset_target=True`` the env draws a new goal from its own
distribution when the current one is reached, in the middle of the episode. The curriculum keeps that rule:
it chooses the goal at each episode start (where the paper's curriculum acts), and the mid-episode goals are
the env's own draws, shown in the observation as usual. (The registered ids have ``reset_target=False``: the
goal stays for the whole episode and reward 1 is earned at every step spent on it.)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

#: Rejection rounds before giving up (an acceptance rate near 0 means no goal is compatible with the start).
_MAX_ROUNDS = 100


def is_robotics_maze(env: gym.Env) -> bool:
    """Whether ``env`` is one of gymnasium-robotics' PointMaze/AntMaze environments (``maze_v4.MazeEnv``).

    :param env: an environment, wrapped or not
    :return: True for ``PointMaze_*`` and ``AntMaze_*`` (v4 and v5) ids
    """
    unwrapped: Any = env.unwrapped
    maze = getattr(unwrapped, "maze", None)
    return (
        all(hasattr(maze, name) for name in ("unique_goal_locations", "unique_reset_locations", "maze_size_scaling"))
        and all(hasattr(unwrapped, name) for name in ("position_noise_range", "generate_reset_pos", "update_target_site_pos"))
        and _agent(unwrapped) is not None
    )


def _agent(unwrapped: Any) -> Any:
    """The inner MuJoCo env that holds the agent's state (``point_env`` or ``ant_env``)."""
    return getattr(unwrapped, "point_env", None) or getattr(unwrapped, "ant_env", None)


def _cell_centre(unwrapped: Any, positions: np.ndarray) -> np.ndarray:
    """Centres ``(..., 2)`` of the cells holding ``positions`` ``(..., 2)`` (``Maze.cell_xy_to_rowcol`` and back)."""
    maze = unwrapped.maze
    scale = maze.maze_size_scaling
    row = np.floor((maze.y_map_center - positions[..., 1]) / scale)
    col = np.floor((positions[..., 0] + maze.x_map_center) / scale)
    return np.stack([(col + 0.5) * scale - maze.x_map_center, maze.y_map_center - (row + 0.5) * scale], axis=-1)


def _start_centre(unwrapped: Any) -> np.ndarray:
    """Centre of the cell the episode started in (``reset_pos`` is that centre plus noise)."""
    return _cell_centre(unwrapped, np.asarray(unwrapped.reset_pos, dtype=np.float64))


def start_radius(unwrapped: Any) -> float:
    """The env's minimum start-goal distance: half a cell (``maze_v4``), or 0.5 in AntMaze v3's older ``maze.MazeEnv``.

    :param unwrapped: the unwrapped maze env
    :return: the distance a reset cell's centre must exceed from the goal
    """
    if type(unwrapped).generate_reset_pos.__module__.endswith(".maze.maze"):
        return 0.5
    return 0.5 * float(unwrapped.maze.maze_size_scaling)


def _allowed_resets(unwrapped: Any, goals: np.ndarray) -> np.ndarray:
    """``|A(g)|``: reset cells more than half a cell from each goal ``(n, 2)``, as counts ``(n,)``."""
    resets = np.asarray(unwrapped.maze.unique_reset_locations, dtype=np.float64).reshape(-1, 2)
    distances = np.linalg.norm(goals[:, None, :] - resets[None, :, :], axis=-1)
    return np.sum(distances > start_radius(unwrapped), axis=1)


def _env_goal_draws(unwrapped: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` draws of ``generate_target_goal`` plus ``add_xy_position_noise``, vectorised."""
    cells = np.asarray(unwrapped.maze.unique_goal_locations, dtype=np.float64).reshape(-1, 2)
    scale = unwrapped.maze.maze_size_scaling
    noise = rng.uniform(-unwrapped.position_noise_range, unwrapped.position_noise_range, size=(n, 2)) * scale
    return cells[rng.integers(len(cells), size=n)] + noise


def robotics_maze_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` goals from the maze's own goal distribution, given the start of the running episode.

    :param env: the unwrapped PointMaze/AntMaze env, already reset for the episode
    :param n: number of candidates
    :param rng: the generator to draw from (the env's ``np_random`` is untouched)
    :return: goals ``(n, 2)``, float64 like the env's
    """
    start = _start_centre(env)
    radius = start_radius(env)
    resets = np.asarray(env.maze.unique_reset_locations, dtype=np.float64).reshape(-1, 2)
    start_is_a_reset_cell = bool(np.any(np.all(np.isclose(resets, start), axis=1)))
    # A disc of radius s/2 holds at most 2 cell centres: |A(g)| >= |R| - 2 for every goal, so this bound keeps
    # the acceptance probability below 1.
    bound = max(len(resets) - 2, 1)
    accepted: list[np.ndarray] = []
    remaining = n
    for _ in range(_MAX_ROUNDS):
        draws = _env_goal_draws(env, max(2 * remaining, 16), rng)
        keep = np.linalg.norm(draws - start, axis=1) > radius
        if start_is_a_reset_cell:
            # The env drew the start uniformly among A(g): weight each goal by 1 / |A(g)|.
            allowed = np.maximum(_allowed_resets(env, draws), 1)
            keep &= rng.uniform(size=len(draws)) < bound / allowed
        accepted.append(draws[keep][:remaining])
        remaining -= len(accepted[-1])
        if remaining == 0:
            return np.concatenate(accepted)
    raise RuntimeError(
        f"No goal of {type(env).__name__}'s goal cells lies more than half a cell from the start {start.tolist()}: "
        "the maze map needs a goal cell ('g', 'c' or 0) other than the start cell."
    )


def set_robotics_maze_goal(env: Any, goal: np.ndarray) -> dict[str, np.ndarray] | None:
    """Make ``goal`` the episode's goal in the env (reward, success, target site); keep the env's start rule.

    :param env: the unwrapped PointMaze/AntMaze env
    :param goal: the goal ``(2,)``
    :return: the new start observation when the start had to be re-drawn (the goal lay within half a cell of
        its cell centre), else None
    """
    env.goal = np.array(goal, dtype=np.float64).reshape(2)
    env.update_target_site_pos()
    if np.linalg.norm(_start_centre(env) - env.goal) > start_radius(env):
        return None
    # The env's own rule: a reset cell more than half a cell from the goal, plus noise (MazeEnv.reset).
    env.reset_pos = env.add_xy_position_noise(env.generate_reset_pos())
    agent = _agent(env)
    agent.init_qpos[:2] = env.reset_pos
    qpos = np.array(agent.data.qpos, copy=True)
    qpos[:2] = env.reset_pos
    agent.set_state(qpos, np.array(agent.data.qvel, copy=True))
    agent_obs = agent._get_obs()
    # PointEnv._get_obs returns (obs, info); AntEnv's returns obs.
    if isinstance(agent_obs, tuple):
        agent_obs = agent_obs[0]
    return env._get_obs(agent_obs)
