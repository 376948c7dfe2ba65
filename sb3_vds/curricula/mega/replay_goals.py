"""Goals from the replay buffer: MEGA's candidates are goals the agent has achieved (Pitis et al. 2020, Section 4).

:class:`ReplayGoalProposer` draws candidates uniformly, with replacement, from the achieved goals of the
stored transitions (the next observation's ``achieved_goal``) of completed episodes, for every starting env at
once; :class:`DesiredGoalRecord` keeps the env's own desired goals, which OMEGA compares with them (Section 5).

Validity. An achieved goal becomes a behavioural goal, so it must be a goal the env accepts:

- sb3_vds's mazes (MazeA/B/C): the particle never enters a wall, so every achieved goal lies in a free cell;
  candidates are checked with the maze's own ``is_free`` anyway (a float32 position within rounding of a cell
  edge), as the env's ``set_goal`` refuses goals in walls.
- Envs whose ``desired_goal`` space has finite bounds (the mazes, panda-gym): candidates outside them are
  filtered out.
- Where it does not hold: Fetch, Hand and gymnasium-robotics' PointMaze/AntMaze declare unbounded goal spaces,
  so nothing is filtered there: a block knocked off Fetch's table becomes a goal below the table, a dropped Hand
  object a goal beside the palm (goals the env itself never draws). Pass ``goal_filter`` to exclude them: a
  callable, or a name of :data:`GOAL_FILTERS` (``"goal-box"``: inside the box of the env's own goals).
- Where an achieved goal is not a goal the env can represent (highway-env parking: the car's velocity; a goal is at
  rest), the family's goal map (:func:`~sb3_vds.envs.goal_sources.builtin_goal_map`) or the user's ``goal_map``
  turns it into one before the filters. On PointMaze/AntMaze an achieved goal within half a cell of the episode's start makes
  the env re-draw the start (its own start rule), after the goal was scored from the old start.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_vds.envs.goal_checks import OWN_GOAL_ENV_ROUTE
from sb3_vds.envs.goal_sources import GoalMap, builtin_goal_map
from sb3_vds.envs.panda import is_panda_task_env
from sb3_vds.envs.parking import is_parking_env
from sb3_vds.envs.robotics_mazes import is_robotics_maze

#: ``goal_filter(goals (k, goal_dim)) -> bools (k,)``: True for goals the env may take as its goal.
GoalFilter = Callable[[np.ndarray], np.ndarray]
#: Margin of :func:`goal_box_filter`'s box on every side, as a share of its widest side.
GOAL_BOX_MARGIN = 0.05
#: Goals drawn from the env's own distribution to find :func:`goal_box_filter`'s box.
GOAL_BOX_DRAWS = 1000


def goal_box_filter(goal_env: Any, rng: np.random.Generator) -> GoalFilter:
    """A filter keeping the achieved goals that lie inside the box of the env's own goals.

    The box spans :data:`GOAL_BOX_DRAWS` goals of env 0's own goal distribution (``goal_env.draw_env_goals``, the goals
    uniform HER trains on), per dimension, widened by :data:`GOAL_BOX_MARGIN` of its widest side on every side (a goal
    the env draws at a fixed height, Fetch Push's table, keeps a margin there too). On Fetch it keeps the block on the
    table and in the goal region, and drops a block knocked off the table or lifted in Push; on Hand, a dropped object.

    :param goal_env: the :class:`~sb3_vds.VecGoalCurriculum`
    :param rng: the generator of the draw's seed
    :return: ``goal_filter(goals (k, goal_dim)) -> bools (k,)``
    """
    goals = np.asarray(goal_env.draw_env_goals(GOAL_BOX_DRAWS, int(rng.integers(2**63))), dtype=np.float64)
    goals = goals.reshape(GOAL_BOX_DRAWS, -1)
    low, high = goals.min(axis=0), goals.max(axis=0)
    pad = GOAL_BOX_MARGIN * float(np.max(high - low)) + 1e-6
    low, high = low - pad, high + pad

    def inside_goal_box(candidates: np.ndarray) -> np.ndarray:
        flat = np.asarray(candidates, dtype=np.float64).reshape(len(candidates), -1)
        return np.all((flat >= low) & (flat <= high), axis=1)

    return inside_goal_box


#: Goal filters by name (``MEGACallback(goal_filter="goal-box")``, ``--goal-filter goal-box``, ``[goal-filter=goal-box]``):
#: each builds a filter from the goal env and a generator when training starts; ``"none"`` keeps every valid goal.
GOAL_FILTERS: dict[str, Callable[[Any, np.random.Generator], GoalFilter | None]] = {
    "none": lambda goal_env, rng: None,
    "goal-box": goal_box_filter,
}
#: Rejection rounds before the proposer falls back to filtering the whole buffer.
_REJECTION_ROUNDS = 8


def completed_transitions(replay_buffer: DictReplayBuffer) -> tuple[np.ndarray, np.ndarray]:
    """Slots and env indices of the stored transitions that belong to completed episodes.

    ``HerReplayBuffer`` marks them itself (``ep_length > 0``, zeroed when a slot of the episode is overwritten);
    for a ``DictReplayBuffer`` they are, per env, the transitions up to its last stored ``done`` in
    chronological order.

    :param replay_buffer: the model's replay buffer
    :return: slot indices and env indices, both ``(k,)``
    """
    filled = replay_buffer.buffer_size if replay_buffer.full else replay_buffer.pos
    if isinstance(replay_buffer, HerReplayBuffer):
        slots, envs = np.nonzero(replay_buffer.ep_length[:filled] > 0)
        return slots, envs
    if not isinstance(replay_buffer, DictReplayBuffer):
        raise TypeError(
            "MEGA draws achieved goals from a dict-observation replay buffer (HerReplayBuffer or DictReplayBuffer), "
            f"got {type(replay_buffer).__name__}: use MultiInputPolicy with a goal-conditioned env."
        )
    dones = replay_buffer.dones[:filled] > 0
    # Position of each slot in the order it was written (the oldest first once the buffer has wrapped).
    order = (np.arange(filled) - replay_buffer.pos) % filled if replay_buffer.full else np.arange(filled)
    last_done = np.max(np.where(dones, order[:, None], -1), axis=0, initial=-1)
    slots, envs = np.nonzero(order[:, None] <= last_done[None, :])
    return slots, envs


def maze_is_free(venv: VecEnv) -> Callable[[np.ndarray], np.ndarray] | None:
    """The sb3_vds maze's vectorised ``is_free`` (in this process or env 0's), or None for other envs."""
    layer: Any = venv.unwrapped
    if isinstance(layer, DummyVecEnv):
        maze = layer.envs[0].unwrapped
        return getattr(maze, "is_free", None) if hasattr(maze, "free_mask") else None
    if venv.has_attr("free_mask"):
        return lambda goals: np.asarray(venv.env_method("is_free", goals, indices=[0])[0])
    return None


def env_goal_map(venv: VecEnv) -> GoalMap | None:
    """The goal map of env 0's family (:func:`~sb3_vds.envs.goal_sources.builtin_goal_map`), in this process or
    from a ``CurriculumGoalWrapper`` in env 0's; None where achieved goals are goals as they are.

    :param venv: the training vec env
    :return: the map, or None
    """
    layer: Any = venv.unwrapped
    if isinstance(layer, DummyVecEnv):
        return builtin_goal_map(layer.envs[0])
    if venv.has_attr("curriculum_call"):
        from sb3_vds.common.worker_errors import raise_worker_error

        result = venv.env_method("curriculum_call", "goal_map", indices=[0])[0]
        return raise_worker_error(result, "goal_map of env 0")  # type: ignore[no-any-return]
    return None


def check_goal_settable(venv: VecEnv, owner: str = "MEGACallback") -> None:
    """Refuse, at attach time, envs that cannot take an achieved goal as their goal; name the env and the fix.

    :param venv: the training vec env (the curriculum)
    :param owner: the callback, named in the message
    """
    observation_spaces = getattr(venv.observation_space, "spaces", {})
    for key in ("achieved_goal", "desired_goal"):
        # Its densities are fitted on goals as vectors of numbers: a Discrete goal (one index) has no neighbours.
        if not isinstance(observation_spaces.get(key), (spaces.Box, spaces.MultiBinary)):
            raise ValueError(
                f"{owner} makes achieved goals the envs' goals and fits densities on them as vectors, which needs Box or "
                f"MultiBinary achieved_goal and desired_goal observation spaces; this env's {key} is "
                f"{observation_spaces.get(key)}: use VDSCallback or uniform goals."
            )
    layer: Any = venv.unwrapped
    if not isinstance(layer, DummyVecEnv):
        return  # SubprocVecEnv: VecGoalCurriculum already required set_goal in every worker
    for index, env in enumerate(layer.envs):
        unwrapped: Any = env.unwrapped
        settable = (
            env.has_wrapper_attr("set_goal")
            or is_robotics_maze(env)
            or is_panda_task_env(env)
            or is_parking_env(env)
            or hasattr(unwrapped, "goal")
        )
        if not settable:
            raise ValueError(
                f"{owner}: env {index} ({type(unwrapped).__name__}) has no set_goal(goal) method and no `goal` attribute, "
                f"so an achieved goal cannot become its goal. To fix it, {OWN_GOAL_ENV_ROUTE}."
            )


class ReplayGoalProposer:
    """MEGA's candidates: achieved goals of completed episodes in the replay buffer, drawn uniformly with
    replacement (Pitis et al. 2020, Section 4), valid ones only (see the module's docstring).

    It is the ``proposer`` of a :class:`~sb3_vds.VecGoalCurriculum`: ``proposer(indices, n, rng)`` gives
    ``(len(indices), n, goal_dim)`` candidates for the starting envs ``indices``.

    :param buffer: returns the model's replay buffer (read anew each call: ``load_replay_buffer`` replaces it)
    :param goal_space: the env's ``desired_goal`` space (its finite bounds filter the candidates)
    :param is_free: a vectorised ``is_free(goals) -> bools`` (the sb3_vds mazes), or None
    :param goal_filter: the user's ``goal_filter(goals) -> bools``, or None
    :param goal_map: ``goal_map(goals) -> goals``, applied to the drawn achieved goals before the filters (the env
        family's map, :func:`~sb3_vds.envs.goal_sources.builtin_goal_map`, or the user's), or None
    """

    def __init__(
        self,
        buffer: Callable[[], DictReplayBuffer],
        goal_space: spaces.Box | spaces.MultiBinary,
        is_free: Callable[[np.ndarray], np.ndarray] | None = None,
        goal_filter: GoalFilter | None = None,
        goal_map: GoalMap | None = None,
    ) -> None:
        self._buffer = buffer
        self._goal_map = goal_map
        self.goal_dim = int(np.prod(goal_space.shape or ()))
        # A MultiBinary goal's bits lie in [0, 1]: an achieved goal of the buffer always does.
        low_bound, high_bound = (goal_space.low, goal_space.high) if isinstance(goal_space, spaces.Box) else (0, 1)
        low = np.broadcast_to(low_bound, goal_space.shape).reshape(-1).astype(np.float64)
        high = np.broadcast_to(high_bound, goal_space.shape).reshape(-1).astype(np.float64)
        bounded = np.isfinite(low) | np.isfinite(high)
        self._bounds = (low, high) if np.any(bounded) else None
        self._is_free = is_free
        self._goal_filter = goal_filter
        self._cache_key: tuple[int, ...] | None = None
        self._cache: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._holds_data: int | None = None

    def _transitions(self) -> tuple[np.ndarray, np.ndarray]:
        buffer = self._buffer()
        # Completed transitions change only when a transition is added (pos moves) or the buffer is replaced.
        key = (id(buffer), buffer.pos, int(buffer.full), buffer.buffer_size)
        if key != self._cache_key:
            self._cache = completed_transitions(buffer)
            self._cache_key = key
        return self._cache

    def has_data(self) -> bool:
        """Whether the buffer holds a transition of a completed episode (once it does, it does for good: a
        buffer overwrites its oldest episode only to store a newer one, so this is not recomputed every step)."""
        buffer = self._buffer()
        if self._holds_data != id(buffer):
            self._holds_data = id(buffer) if len(self._transitions()[0]) > 0 else None
        return self._holds_data is not None

    def achieved_goals(self, rows: np.ndarray) -> np.ndarray:
        """The achieved goals of the completed transitions ``rows`` (indices into :func:`completed_transitions`).

        :param rows: indices ``(...)``
        :return: goals ``(..., goal_dim)``
        """
        slots, envs = self._transitions()
        achieved = self._buffer().next_observations["achieved_goal"]  # type: ignore[index]
        return np.asarray(achieved[slots[rows], envs[rows]]).reshape(*np.shape(rows), self.goal_dim)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` achieved goals drawn uniformly with replacement (no validity filter: the density's sample).

        :param n: number of goals
        :param rng: the generator
        :return: goals ``(n, goal_dim)``
        """
        total = len(self._transitions()[0])
        if total == 0:
            raise RuntimeError("The replay buffer holds no completed episode yet: nothing to draw achieved goals from.")
        return self.achieved_goals(rng.integers(total, size=n))

    def valid(self, goals: np.ndarray) -> np.ndarray:
        """Which goals the env may take as its goal: inside the finite bounds, in free cells, the filter's.

        :param goals: goals ``(k, goal_dim)``
        :return: bools ``(k,)``
        """
        ok = np.all(np.isfinite(goals), axis=1)
        if self._bounds is not None:
            low, high = self._bounds
            ok &= np.all((goals >= low) & (goals <= high), axis=1)
        if self._is_free is not None and np.any(ok):
            ok &= np.asarray(self._is_free(goals), dtype=bool).reshape(-1)
        if self._goal_filter is not None and np.any(ok):
            ok &= np.asarray(self._goal_filter(goals), dtype=bool).reshape(-1)
        return ok

    def candidates(self, rows: np.ndarray) -> np.ndarray:
        """The achieved goals ``rows`` as candidates: through the goal map, if any.

        :param rows: indices ``(k,)`` into the completed transitions
        :return: goals ``(k, goal_dim)``
        """
        goals = self.achieved_goals(rows)
        if self._goal_map is None:
            return goals
        mapped = np.asarray(self._goal_map(goals))
        if mapped.shape != goals.shape:
            raise ValueError(
                f"goal_map must return goals of the shape it was given, {goals.shape} (one goal per row), got {mapped.shape}."
            )
        return mapped

    def __call__(self, indices: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """Candidates for the starting envs ``indices``: valid achieved goals, uniform with replacement.

        :param indices: the starting envs
        :param n: candidates per env
        :param rng: the curriculum's generator
        :return: candidates ``(len(indices), n, goal_dim)``
        """
        total = len(self._transitions()[0])
        if total == 0:
            raise RuntimeError("The replay buffer holds no completed episode yet: nothing to propose.")
        count = len(indices) * n
        rows = rng.integers(total, size=count)
        goals = self.candidates(rows)
        invalid = np.flatnonzero(~self.valid(goals))
        # Drawing again where a draw was invalid keeps the draw uniform over the valid achieved goals.
        for _ in range(_REJECTION_ROUNDS):
            if len(invalid) == 0:
                break
            redraw = self.candidates(rng.integers(total, size=len(invalid)))
            goals[invalid] = redraw
            invalid = invalid[~self.valid(redraw)]
        if len(invalid) > 0:
            pool = np.flatnonzero(self.valid(self.candidates(np.arange(total))))
            if len(pool) == 0:
                raise RuntimeError(
                    "None of the replay buffer's achieved goals is a valid goal of the env (outside the desired_goal "
                    "space's bounds, in a wall, or refused by goal_filter): loosen goal_filter, or use VDSCallback."
                )
            goals[invalid] = self.candidates(pool[rng.integers(len(pool), size=len(invalid))])
        return goals.reshape(len(indices), n, self.goal_dim)


class DesiredGoalRecord:
    """The env's own desired goals at episode starts, the last ``capacity`` of them (OMEGA's p_dg sample).

    The replay buffer's ``desired_goal`` is the behavioural goal the curriculum chose, not the env's: OMEGA
    (Section 5) compares the achieved-goal density with the env's own goal distribution, so the callback
    records the start observation's ``desired_goal`` before the curriculum replaces it.

    :param goal_dim: the goals' size
    :param capacity: goals kept (the oldest are overwritten)
    """

    def __init__(self, goal_dim: int, capacity: int = 10_000) -> None:
        self.goals = np.zeros((capacity, goal_dim))
        self.count = 0

    def __len__(self) -> int:
        return min(self.count, len(self.goals))

    def add(self, goals: np.ndarray) -> None:
        """Record goals ``(k, goal_dim)``, vectorised."""
        goals = np.asarray(goals, dtype=np.float64).reshape(-1, self.goals.shape[1])[-len(self.goals) :]
        positions = (self.count + np.arange(len(goals))) % len(self.goals)
        self.goals[positions] = goals
        self.count += len(goals)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` recorded goals drawn uniformly with replacement.

        :param n: number of goals
        :param rng: the generator
        :return: goals ``(n, goal_dim)``
        """
        return self.goals[rng.integers(len(self), size=n)]

    def get_state(self) -> dict[str, Any]:
        """The recorded goals and their count, for a resumed run."""
        # A tensor: the saved state is read with torch.load(weights_only=True).
        return {"goals": th.from_numpy(self.goals[: len(self)].copy()), "count": self.count}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_state`'s output."""
        goals = np.asarray(state["goals"], dtype=np.float64).reshape(-1, self.goals.shape[1])[: len(self.goals)]
        self.goals[: len(goals)] = goals
        self.count = int(state["count"])
