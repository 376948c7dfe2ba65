"""The paper's 2-D navigation mazes (Appendix C) as goal-conditioned gymnasium environments.

A point particle lives in ``[-1, 1]^2``, tiled by a 13 x 13 grid of cells read from a layout
(:mod:`sb3_vds.envs.layouts`). Coordinates follow the reference implementation: the first coordinate
``p0`` runs along the layout's rows (top to bottom), the second ``p1`` along its columns (left to right);
cell ``(i, j)`` spans ``p0`` in ``[-1 + 2i/13, -1 + 2(i+1)/13)`` and ``p1`` likewise with ``j``.
"""

from __future__ import annotations

from collections import deque
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces
from gymnasium_robotics.core import GoalEnv

from sb3_vds.envs.layouts import MAZE_LAYOUTS, START_CHAR, WALL_CHARS

#: Cells per side of every maze.
GRID_SIZE = 13
#: Seconds per environment step; the step is integrated in ``N_SUBSTEPS`` collision sub-steps.
DT = 0.1
N_SUBSTEPS = 10
#: Success (and reward 0) within this Euclidean distance of the goal.
DISTANCE_THRESHOLD = 0.1
#: Pixels per cell in ``rgb_array`` renders.
RENDER_CELL_PX = 16

SeedLike = int | np.random.Generator | None


def layout_masks(layout: tuple[str, ...]) -> tuple[np.ndarray, tuple[int, int]]:
    """Parse a layout into its free-cell mask and start cell.

    :param layout: 13 strings of 13 characters (see :mod:`sb3_vds.envs.layouts`)
    :return: boolean ``(13, 13)`` mask of free cells, and the ``(row, column)`` of the start cell
    """
    if len(layout) != GRID_SIZE or any(len(row) != GRID_SIZE for row in layout):
        raise ValueError(f"A maze layout must be {GRID_SIZE} rows of {GRID_SIZE} characters.")
    free = np.array([[char not in WALL_CHARS for char in row] for row in layout], dtype=bool)
    starts = [(i, j) for i, row in enumerate(layout) for j, char in enumerate(row) if char == START_CHAR]
    if len(starts) != 1:
        raise ValueError(f"A maze layout needs exactly one start cell {START_CHAR!r}, found {len(starts)}.")
    return free, starts[0]


def reachable_cells(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Free cells connected to ``start`` through shared cell edges (breadth-first search).

    Edge connectivity is the particle's: a diagonal move between two cells whose shared neighbours are
    both walls would have to pass exactly through the corner point, and no layout has such a pair
    (checked by the tests).

    :param free: boolean ``(13, 13)`` mask of free cells
    :param start: ``(row, column)`` of the start cell
    :return: boolean ``(13, 13)`` mask of the reachable cells
    """
    reachable = np.zeros_like(free)
    reachable[start] = True
    queue = deque([start])
    while queue:
        i, j = queue.popleft()
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            ni, nj = i + di, j + dj
            if 0 <= ni < free.shape[0] and 0 <= nj < free.shape[1] and free[ni, nj] and not reachable[ni, nj]:
                reachable[ni, nj] = True
                queue.append((ni, nj))
    return reachable


def position_to_cell(position: np.ndarray) -> np.ndarray:
    """Map positions ``(..., 2)`` to integer cells ``(..., 2)``: ``clip(floor((p + 1) / 2 * 13), 0, 12)``.

    :param position: positions in ``[-1, 1]^2``, any leading batch shape
    :return: ``(row, column)`` indices of the cells holding the positions
    """
    cells = np.floor((np.asarray(position, dtype=np.float64) + 1.0) / 2.0 * GRID_SIZE)
    return np.clip(cells, 0, GRID_SIZE - 1).astype(np.int64)


def cell_to_position(cells: np.ndarray, offset: np.ndarray | float = 0.5) -> np.ndarray:
    """Map cells ``(..., 2)`` to positions, ``offset`` in ``[0, 1)`` across the cell (0.5 is the centre).

    :param cells: integer ``(row, column)`` indices
    :param offset: position within each cell, as a fraction of the cell size
    :return: positions ``(..., 2)``
    """
    return -1.0 + 2.0 * (np.asarray(cells, dtype=np.float64) + offset) / GRID_SIZE


def cell_to_position32(cells: np.ndarray, offset: np.ndarray | float = 0.5) -> np.ndarray:
    """:func:`cell_to_position` rounded to float32 without leaving the cells.

    A position within half a float32 step of a cell edge can round onto the neighbouring cell (a wall, maybe);
    such coordinates are moved towards their cell's centre by one float32 step at a time until they are back.

    :param cells: integer ``(row, column)`` indices
    :param offset: position within each cell, as a fraction of the cell size
    :return: float32 positions ``(..., 2)``, each in its cell
    """
    cells = np.asarray(cells, dtype=np.int64)
    positions = cell_to_position(cells, offset).astype(np.float32)
    centres = cell_to_position(cells).astype(np.float32)
    outside = position_to_cell(positions) != cells
    while np.any(outside):
        positions = np.where(outside, np.nextafter(positions, centres), positions)
        outside = position_to_cell(positions) != cells
    return positions


def goal_distance(goal_a: np.ndarray, goal_b: np.ndarray) -> np.ndarray:
    """Euclidean distance over the last axis."""
    return np.linalg.norm(np.asarray(goal_a) - np.asarray(goal_b), axis=-1)


class MazeEnv(GoalEnv):
    """A point particle in a 13 x 13 maze; the agent sets its velocity and must reach a goal position.

    Observation, achieved goal and desired goal are 2-D positions. Each step integrates the velocity
    ``clip(action, -1, 1)`` for ``DT`` seconds in ``N_SUBSTEPS`` sub-steps; a sub-step that would enter a
    wall cell is not taken and the particle stays put for the rest of the step (Appendix C). Reward is 0
    within ``DISTANCE_THRESHOLD`` of the goal and -1 otherwise; episodes never terminate (the registered
    ids truncate them after 50 steps). Goals are drawn uniformly over free cells with uniform jitter inside
    the cell; ``reset(options={"goal": g})`` uses ``g`` instead.

    :param maze_name: key of :data:`sb3_vds.envs.layouts.MAZE_LAYOUTS` (``"MazeA"``, ``"MazeB"``, ``"MazeC"``;
        default ``"MazeA"``), or with ``layout`` the custom maze's name in messages (default ``"custom maze"``)
    :param layout: a custom layout, instead of one of ``MAZE_LAYOUTS``
    :param render_mode: ``None`` or ``"rgb_array"``
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        maze_name: str | None = None,
        layout: tuple[str, ...] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if layout is not None:
            maze_name = maze_name or "custom maze"
        else:
            maze_name = maze_name or "MazeA"
            if maze_name not in MAZE_LAYOUTS:
                raise ValueError(f"Unknown maze {maze_name!r}; choose one of {sorted(MAZE_LAYOUTS)} or pass layout=.")
            layout = MAZE_LAYOUTS[maze_name]
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}.")
        self.maze_name = maze_name
        self.layout = tuple(layout)
        self.render_mode = render_mode
        self.free_mask, self.start_cell = layout_masks(self.layout)
        self.reachable_mask = reachable_cells(self.free_mask, self.start_cell)
        self.free_cells = np.argwhere(self.free_mask)
        self.start_position = cell_to_position(np.array(self.start_cell))
        self.distance_threshold = DISTANCE_THRESHOLD

        box = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

        self.position = self.start_position.copy()
        self.goal = self.start_position.copy()

    # Goals -------------------------------------------------------------------------------------------

    def sample_goals(self, n: int, seed: SeedLike = None) -> np.ndarray:
        """Draw ``n`` goals i.i.d. from the environment's own goal distribution, in one vectorised call.

        :param n: number of goals
        :param seed: a generator or a seed for a fresh one; ``None`` uses the environment's ``np_random``
        :return: float32 array ``(n, 2)``
        """
        rng = self.np_random if seed is None else np.random.default_rng(seed)
        cells = self.free_cells[rng.integers(len(self.free_cells), size=n)]
        # float32 like the observation, so that the env's goal and obs["desired_goal"] are the same number.
        return cell_to_position32(cells, rng.random((n, 2)))

    def set_goal(self, goal: np.ndarray) -> None:
        """Make ``goal`` the goal of the running episode (rewards and success follow it from now on).

        :param goal: a position in the free space, shape ``(2,)``
        """
        self.goal = self._validate_goal(goal)

    def is_free(self, position: np.ndarray) -> np.ndarray:
        """Whether positions lie in free cells (and inside ``[-1, 1]^2``).

        :param position: positions ``(..., 2)``
        :return: booleans ``(...)``
        """
        position = np.asarray(position, dtype=np.float64)
        inside = np.all(np.abs(position) <= 1.0, axis=-1)
        cells = position_to_cell(position)
        return inside & self.free_mask[cells[..., 0], cells[..., 1]]

    def is_reachable(self, position: np.ndarray) -> np.ndarray:
        """Whether positions lie in free cells connected to the start (MazeC's centre is not).

        :param position: positions ``(..., 2)``
        :return: booleans ``(...)``
        """
        cells = position_to_cell(position)
        return self.is_free(position) & self.reachable_mask[cells[..., 0], cells[..., 1]]

    def _validate_goal(self, goal: Any) -> np.ndarray:
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise ValueError(f"A maze goal is a finite position of shape (2,), got {goal!r}.")
        # Checked as the observation holds it (float32): a float64 goal may round into the next cell.
        rounded = goal.astype(np.float32).astype(np.float64)
        if not self.is_free(rounded):
            raise ValueError(
                f"Goal {goal.tolist()} is not in the free space of {self.maze_name}: use a position inside a free cell "
                "(see env.free_mask and env.sample_goals)."
            )
        return rounded

    # Gymnasium API -----------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Put the particle on the start cell's centre and choose the goal.

        :param seed: seed of the environment's ``np_random``
        :param options: ``{"goal": g}`` to choose the goal instead of sampling it
        :return: observation and info
        """
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"goal"}
        if unknown:
            raise ValueError(f"Unknown reset options {sorted(unknown)}; MazeEnv accepts only 'goal'.")
        self.position = self.start_position.copy()
        if options.get("goal") is not None:
            self.goal = self._validate_goal(options["goal"])
        else:
            self.goal = self.sample_goals(1)[0].astype(np.float64)
        return self._get_obs(), {"is_success": self._is_success()}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict]:
        """Integrate the velocity ``action`` for one step, stopping at the first sub-step into a wall.

        :param action: velocity in ``[-1, 1]^2`` (clipped)
        :return: observation, reward, terminated (always False), truncated (False), info with ``is_success``
        """
        velocity = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        delta = velocity * DT / N_SUBSTEPS
        for _ in range(N_SUBSTEPS):
            candidate = self.position + delta
            if not self.is_free(candidate):
                break
            self.position = candidate
        obs = self._get_obs()
        info = {"is_success": self._is_success()}
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        return obs, reward, False, False, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Sparse reward, vectorised over any leading batch shape: 0 within the threshold, else -1.

        :param achieved_goal: positions ``(..., 2)``
        :param desired_goal: goals ``(..., 2)``
        :param info: unused (HER passes the infos of the transitions)
        :return: float32 rewards ``(...)``
        """
        return (goal_distance(achieved_goal, desired_goal) <= self.distance_threshold).astype(np.float32) - 1.0

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> bool:
        """Episodes never terminate; reaching the goal is rewarded at every step spent there."""
        return False

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> bool:
        """Truncation is the ``TimeLimit`` wrapper's (50 steps for the registered ids)."""
        return False

    def _is_success(self) -> float:
        obs_position = self.position.astype(np.float32)
        return float(goal_distance(obs_position, self.goal.astype(np.float32)) <= self.distance_threshold)

    def _get_obs(self) -> dict[str, np.ndarray]:
        position = self.position.astype(np.float32)
        return {"observation": position.copy(), "achieved_goal": position.copy(), "desired_goal": self.goal.astype(np.float32)}

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """Draw walls (dark), free cells (light), the goal's success disc (green) and the agent (red).

        :return: uint8 image ``(208, 208, 3)`` in ``rgb_array`` mode, else None
        """
        if self.render_mode != "rgb_array":
            return None
        size = GRID_SIZE * RENDER_CELL_PX
        image = np.where(np.kron(self.free_mask, np.ones((RENDER_CELL_PX, RENDER_CELL_PX), dtype=bool))[..., None], 235, 40)
        image = np.repeat(image, 3, axis=2).astype(np.uint8)
        # Pixel centres in world coordinates: rows follow p0, columns p1.
        coords = -1.0 + 2.0 * (np.arange(size) + 0.5) / size
        p0, p1 = np.meshgrid(coords, coords, indexing="ij")

        def disc(center: np.ndarray, radius: float) -> np.ndarray:
            return (p0 - center[0]) ** 2 + (p1 - center[1]) ** 2 <= radius**2

        image[disc(self.goal, self.distance_threshold)] = (60, 180, 75)
        image[disc(self.position, 0.5 / GRID_SIZE)] = (220, 40, 40)
        return image
