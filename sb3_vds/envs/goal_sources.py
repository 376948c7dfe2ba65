"""Drawing candidate goals from an environment's own goal distribution, and setting an episode's goal.

VDS draws N candidates at every training-episode start (Section 3.2 of the paper). A *goal source* wraps one
environment and does two things: ``sample(n, seed)`` draws ``n`` i.i.d. goals, and ``set_goal(goal)`` makes
``goal`` the running episode's goal, so that rewards and ``info["is_success"]`` follow it.

Supported out of the box: the sb3_vds mazes (they have ``sample_goals``/``set_goal`` methods), the four
gymnasium-robotics Fetch tasks and the nine Hand tasks (vectorised re-implementations of their
``_sample_goal``, checked against it by the tests), gymnasium-robotics' PointMaze/AntMaze
(:mod:`sb3_vds.envs.robotics_mazes`), panda-gym's goal tasks (:mod:`sb3_vds.envs.panda`), highway-env's
``parking-v0`` (:mod:`sb3_vds.envs.parking`), and any env with ``_sample_goal`` that keeps its goal in ``goal``
(one call per candidate; ``goal`` may first be set in ``reset()``). Any other goal env follows one protocol: the env, or
a gym wrapper around it, has ``sample_goals(n, rng) -> (n, goal_dim)`` and ``set_goal(goal)``; for the
simplest case a *proposer* callable (``proposer=``) replaces ``sample_goals``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from sb3_vds._deprecation import renamed_argument, renamed_names
from sb3_vds.common.worker_errors import INFO_KEY, WorkerError, run_captured
from sb3_vds.envs.goal_checks import OWN_GOAL_ENV_ROUTE, check_candidates
from sb3_vds.envs.panda import is_panda_task_env, panda_goals, set_panda_goal
from sb3_vds.envs.parking import is_parking_env, parking_features, parking_goal_map, parking_goals, set_parking_goal
from sb3_vds.envs.robotics_mazes import is_robotics_maze, robotics_maze_goals, set_robotics_maze_goal

#: ``proposer(env, n, rng) -> goals (n, *goal_shape)``: proposes candidates for an env sb3_vds does not know
#: (``env`` is the unwrapped environment, already reset for the new episode).
GoalProposer = Callable[[gym.Env, int, np.random.Generator], np.ndarray]
#: ``goal_map(goals (k, goal_dim)) -> goals (k, goal_dim)``: turns achieved goals into goals the env can take (a
#: curriculum that proposes achieved goals, MEGA/OMEGA, applies it before a goal is set).
GoalMap = Callable[[np.ndarray], np.ndarray]


def _quat_from_angle_and_axis(angle: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Batched ``quat_from_angle_and_axis`` of gymnasium-robotics' manipulate envs: ``(n,)``, ``(n, 3)`` -> ``(n, 4)``."""
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    quat = np.concatenate([np.cos(angle / 2.0)[:, None], np.sin(angle / 2.0)[:, None] * axis], axis=-1)
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def _quat_mul(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Hamilton product over the last axis (w, x, y, z)."""
    w0, x0, y0, z0 = np.moveaxis(q0, -1, 0)
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    return np.stack(
        [
            w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1,
            w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1,
            w0 * y1 + y0 * w1 + z0 * x1 - x0 * z1,
            w0 * z1 + z0 * w1 + x0 * y1 - y0 * x1,
        ],
        axis=-1,
    )


def _fetch_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Vectorised ``BaseFetchEnv._sample_goal`` (gymnasium-robotics 1.4.2): independent of the state."""
    goals = env.initial_gripper_xpos[:3] + rng.uniform(-env.target_range, env.target_range, size=(n, 3))
    if env.has_object:
        goals += env.target_offset
        goals[:, 2] = env.height_offset
        if env.target_in_the_air:
            in_air = rng.uniform(size=n) < 0.5
            goals[:, 2] += np.where(in_air, rng.uniform(0, 0.45, size=n), 0.0)
    return goals


def _hand_reach_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Vectorised ``MujocoHandReachEnv._sample_goal``: thumb and one other fingertip meet above the palm."""
    from gymnasium_robotics.envs.shadow_dexterous_hand.reach import FINGERTIP_SITE_NAMES

    thumb_idx = FINGERTIP_SITE_NAMES.index("robot0:S_thtip")
    finger_choices = np.array([i for i in range(len(FINGERTIP_SITE_NAMES)) if i != thumb_idx])
    finger_idx = finger_choices[rng.integers(len(finger_choices), size=n)]
    meeting_pos = env.palm_xpos + np.array([0.0, -0.09, 0.05]) + rng.normal(scale=0.005, size=(n, 3))
    goals = np.repeat(env.initial_goal.copy().reshape(1, -1, 3), n, axis=0)
    rows = np.arange(n)
    for idx in (np.full(n, thumb_idx), finger_idx):
        direction = meeting_pos - goals[rows, idx]
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        goals[rows, idx] = meeting_pos - 0.005 * direction
    back_to_origin = rng.uniform(size=n) < 0.1
    goals[back_to_origin] = env.initial_goal.reshape(-1, 3)
    return goals.reshape(n, -1)


def _hand_manipulate_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Vectorised ``BaseManipulateEnv._sample_goal``: target pose relative to the object's current pose."""
    object_qpos = env._utils.get_joint_qpos(env.model, env.data, "object:joint")
    if env.target_position == "random":
        target_pos = object_qpos[:3] + rng.uniform(
            env.target_position_range[:, 0], env.target_position_range[:, 1], size=(n, 3)
        )
    elif env.target_position in ("ignore", "fixed"):
        target_pos = np.repeat(object_qpos[None, :3], n, axis=0)
    else:
        raise ValueError(f"Unknown target_position option {env.target_position!r}.")
    if env.target_rotation in ("z", "parallel"):
        angle = rng.uniform(-np.pi, np.pi, size=n)
        target_quat = _quat_from_angle_and_axis(angle, np.tile([0.0, 0.0, 1.0], (n, 1)))
        if env.target_rotation == "parallel":
            parallel = np.asarray(env.parallel_quats)[rng.integers(len(env.parallel_quats), size=n)]
            target_quat = _quat_mul(target_quat, parallel)
    elif env.target_rotation == "xyz":
        angle = rng.uniform(-np.pi, np.pi, size=n)
        target_quat = _quat_from_angle_and_axis(angle, rng.uniform(-1.0, 1.0, size=(n, 3)))
    elif env.target_rotation in ("ignore", "fixed"):
        target_quat = np.repeat(object_qpos[None, 3:], n, axis=0)
    else:
        raise ValueError(f"Unknown target_rotation option {env.target_rotation!r}.")
    target_quat = target_quat / np.linalg.norm(target_quat, axis=-1, keepdims=True)
    return np.concatenate([target_pos, target_quat], axis=-1)


def looped_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """Any env with ``_sample_goal``: one call per candidate, with ``rng`` in place of the env's stream.

    The env's ``np_random`` also places objects; drawing candidates from it would make episodes differ from
    a uniform baseline's (the same seed must give the same episodes), so it is swapped out for the duration.
    """
    saved = env._np_random
    env._np_random = rng
    try:
        return np.stack([np.asarray(env._sample_goal(), dtype=np.float64) for _ in range(n)])
    finally:
        env._np_random = saved


def builtin_proposer(env: gym.Env) -> GoalProposer | None:
    """The proposer sb3_vds has built in for ``env``'s family (vectorised for gymnasium-robotics' tasks), the per-call
    fallback for the Fetch idiom, or None.

    :param env: an environment (wrapped or not)
    :return: a :data:`GoalProposer`, or None when ``env`` has no known goal distribution
    """
    unwrapped: Any = env.unwrapped
    if all(hasattr(unwrapped, name) for name in ("initial_gripper_xpos", "target_range", "has_object", "_sample_goal")):
        return _fetch_goals
    if all(hasattr(unwrapped, name) for name in ("palm_xpos", "initial_goal", "_sample_goal")):
        return _hand_reach_goals
    if all(
        hasattr(unwrapped, name) for name in ("target_position", "target_rotation", "target_position_range", "_sample_goal")
    ):
        return _hand_manipulate_goals
    if is_robotics_maze(env):
        return robotics_maze_goals
    if is_panda_task_env(env):
        return panda_goals
    if is_parking_env(env):
        return parking_goals
    if hasattr(unwrapped, "_sample_goal"):
        # The Fetch idiom: reset() sets self.goal = self._sample_goal(), so `goal` may not exist before the first reset.
        return looped_goals
    return None


def builtin_goal_map(env: gym.Env) -> GoalMap | None:
    """The map from achieved goals to valid goals of an env family sb3_vds ships an adapter for, or None where an
    achieved goal already is one.

    - highway-env ``parking-v0``: an achieved goal is the car's pose and velocity; a goal is a pose at rest, so the
      velocity features become 0 and ``(cos_h, sin_h)`` a unit vector (:func:`~sb3_vds.envs.parking.parking_goal_map`).
    - the sb3_vds mazes, gymnasium-robotics' PointMaze/AntMaze, Fetch, Hand and panda-gym: None; their achieved goals
      (positions, fingertip positions, object poses with unit quaternions) are goals of the same kind. Whether one is
      a goal the env itself would draw (on Fetch's table, say) is ``goal_filter``'s to decide.

    :param env: an environment (wrapped or not)
    :return: the map, or None
    """
    if is_parking_env(env):
        return functools.partial(parking_goal_map, features=parking_features(env))
    return None


class GoalSource:
    """Candidate drawing and goal setting for one environment living in this process.

    Candidates come from the env's own ``sample_goals(n, rng)`` (the env's, or a gym wrapper's, together with
    ``set_goal``), else from ``proposer``, else from sb3_vds's built-in proposer for the env
    (:func:`builtin_proposer`); they are checked (shape, finite, inside the ``desired_goal`` space,
    outside the walls of the sb3_vds mazes) before the curriculum scores them. Goals are set through the env's
    own ``set_goal`` when it has one (also with a ``proposer``), else as the built-in env needs.

    :param env: the environment (any gymnasium wrappers around it are fine)
    :param proposer: how to propose candidates, for envs sb3_vds does not know; it is called with the
        unwrapped env, the number of candidates and a ``np.random.Generator``
    :param candidate_sampler: the deprecated name of ``proposer``
    """

    def __init__(
        self, env: gym.Env, proposer: GoalProposer | None = None, candidate_sampler: GoalProposer | None = None
    ) -> None:
        proposer = renamed_argument(type(self).__name__, "candidate_sampler", "proposer", candidate_sampler, proposer)
        self.env = env
        unwrapped: Any = env.unwrapped
        self._own_set_goal = env.has_wrapper_attr("set_goal")
        # The env's own methods, or those of a wrapper such as CurriculumGoalWrapper (then with its proposer).
        self._native = proposer is None and env.has_wrapper_attr("sample_goals") and self._own_set_goal
        self._proposer = proposer if proposer is not None else builtin_proposer(env)
        if not self._native and self._proposer is None:
            raise ValueError(
                f"sb3_vds cannot draw candidate goals for {type(unwrapped).__name__}: it has neither "
                f"sample_goals()/set_goal() nor a goal distribution sb3_vds knows. To fix it, {OWN_GOAL_ENV_ROUTE}."
            )
        if self._native:
            self.origin = f"{type(env).__name__}.sample_goals"
        elif proposer is not None:
            self.origin = f"proposer {getattr(proposer, '__qualname__', repr(proposer))}"
        else:
            self.origin = f"sb3_vds's built-in proposer for {type(unwrapped).__name__}"
        spaces = getattr(env.observation_space, "spaces", None)
        self._goal_space = spaces.get("desired_goal") if isinstance(spaces, dict) else None
        #: How :meth:`set_goal` sets a goal, as a message about a goal that did not take effect names it.
        self.goal_setter = self._describe_setter()
        # The sb3_vds mazes know their walls: candidates inside them are refused whoever drew them.
        self._is_free = getattr(unwrapped, "is_free", None) if hasattr(unwrapped, "free_mask") else None

    def _describe_setter(self) -> str:
        unwrapped: Any = self.env.unwrapped
        if self._own_set_goal:
            layer: Any = self.env
            while not hasattr(type(layer), "set_goal") and isinstance(layer, gym.Wrapper):
                layer = layer.env
            return f"{type(layer).__name__}.set_goal"
        if is_robotics_maze(self.env):
            return f"{type(unwrapped).__name__}.goal (sb3_vds's adapter for gymnasium-robotics mazes)"
        if is_panda_task_env(self.env):
            return f"{type(unwrapped.task).__name__}.goal (sb3_vds's adapter for panda-gym)"
        if is_parking_env(self.env):
            return f"{type(unwrapped).__name__}'s goal landmark (sb3_vds's adapter for highway-env parking)"
        return f"the goal attribute of {type(unwrapped).__name__} (sb3_vds's fallback for envs with _sample_goal and goal)"

    def sample(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        """Draw ``n`` candidate goals with a generator seeded by ``seed``.

        :param n: number of candidates
        :param seed: seed of a fresh ``np.random.Generator`` (the curriculum draws it from its own stream), or a
            generator to draw from (a ``VecGoalCurriculum`` over a ``CurriculumGoalWrapper`` passes its own)
        :return: candidates ``(n, goal_dim)``
        """
        unwrapped: Any = self.env.unwrapped
        rng = np.random.default_rng(seed)
        if self._native:
            goals = self.env.get_wrapper_attr("sample_goals")(n, rng)
        else:
            assert self._proposer is not None
            goals = self._proposer(unwrapped, n, rng)
        return check_candidates(goals, n, self._goal_space, self.origin, self._is_free)

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> Any:
        """The env's ``compute_reward`` for one goal (:func:`reward_for_one_goal`), or None where the env has none (the
        goal check's reward).

        :param achieved: an achieved goal
        :param desired: a desired goal
        :param info: the step's info
        :return: the reward
        """
        if not self.env.has_wrapper_attr("compute_reward"):
            return None
        return reward_for_one_goal(self.env.get_wrapper_attr("compute_reward"), achieved, desired, info)

    def set_goal(self, goal: np.ndarray) -> dict[str, np.ndarray] | None:
        """Make ``goal`` the running episode's goal, in the env itself (rewards and success follow it).

        :param goal: one goal ``(goal_dim,)``
        :return: the episode's new start observation when setting the goal moved the start (gymnasium-robotics
            mazes keep their start more than half a cell from the goal), else None
        """
        unwrapped: Any = self.env.unwrapped
        goal_shape = None if self._goal_space is None else self._goal_space.shape
        if goal_shape is not None and np.size(goal) != int(np.prod(goal_shape)):
            raise ValueError(
                f"set_goal got a goal of shape {np.shape(goal)}, but {type(unwrapped).__name__}'s desired_goal has shape "
                f"{goal_shape}: pass one goal of the env's goal shape (as sample_goals/the proposer return them)."
            )
        if self._own_set_goal:
            return self.env.get_wrapper_attr("set_goal")(goal)
        if is_robotics_maze(self.env):
            return set_robotics_maze_goal(unwrapped, goal)
        if is_panda_task_env(self.env):
            set_panda_goal(unwrapped, goal)
            return None
        if is_parking_env(self.env):
            set_parking_goal(unwrapped, goal)
            return None
        if not hasattr(unwrapped, "goal"):
            raise ValueError(
                f"{type(unwrapped).__name__} has no set_goal(goal) method and no `goal` attribute: sb3_vds cannot set an "
                f"episode's goal. To fix it, {OWN_GOAL_ENV_ROUTE}."
            )
        # gymnasium-robotics: reset() set self.goal = self._sample_goal(); step() reads self.goal.
        unwrapped.goal = np.array(goal, dtype=np.asarray(unwrapped.goal).dtype).reshape(np.shape(unwrapped.goal))
        return None


def reward_for_one_goal(compute_reward: Callable[..., Any], achieved: np.ndarray, desired: np.ndarray, info: Any) -> float:
    """``compute_reward`` of one goal, as an env's step computes it, else in a batch of one, as HER calls it.

    Both are tried because envs support one or the other: gymnasium-robotics' Hand Pen takes no batch, and an env
    written for HER's batches alone may need one.

    :param compute_reward: the env's ``compute_reward(achieved_goal, desired_goal, info)``
    :param achieved: one achieved goal
    :param desired: one desired goal
    :param info: the step's info
    :return: the reward
    """
    try:
        return float(np.asarray(compute_reward(achieved, desired, info), dtype=np.float64).reshape(-1)[0])
    except Exception as single:
        try:
            batched = compute_reward(np.asarray(achieved)[None], np.asarray(desired)[None], np.array([info]))
            return float(np.asarray(batched, dtype=np.float64).reshape(-1)[0])
        except Exception as batch:
            raise ValueError(
                f"The goal check (is the goal set the one the env rewards?) called the env's compute_reward for one goal, "
                f"which raised {type(single).__name__}: {single}, and for a batch of one, which raised "
                f"{type(batch).__name__}: {batch}: make compute_reward(achieved_goal, desired_goal, info) take one goal or "
                "a batch, or pass check_goals=False to VecGoalCurriculum."
            ) from single


class CurriculumGoalWrapper(gym.Wrapper):
    """Gym wrapper that lets a :class:`~sb3_vds.VecGoalCurriculum` draw candidates and set goals in a subprocess.

    Needed for gymnasium-robotics, panda-gym (and custom) envs under ``SubprocVecEnv``; pass it to
    ``make_vec_env``::

        make_vec_env("FetchPush-v4", n_envs=2, vec_env_cls=SubprocVecEnv, wrapper_class=CurriculumGoalWrapper)

    Inside a worker process, its errors (an env it cannot serve, a proposer that fails) reach the main process
    with their own message through :meth:`curriculum_call`, and so do the env's own ``step``/``reset`` errors
    (in the info dict), instead of killing the worker, once a ``VecGoalCurriculum`` reads them. Before one
    attaches (and in an evaluation env that none wraps), an env's error ends the worker as in SB3.

    :param env: the environment
    :param proposer: see :class:`GoalSource`
    :param candidate_sampler: the deprecated name of ``proposer``
    """

    def __init__(
        self, env: gym.Env, proposer: GoalProposer | None = None, candidate_sampler: GoalProposer | None = None
    ) -> None:
        proposer = renamed_argument(type(self).__name__, "candidate_sampler", "proposer", candidate_sampler, proposer)
        super().__init__(env)
        # Once, not per step: where this wrapper runs decides how its errors travel.
        self._in_worker = _in_worker_process()
        # In the main process the error is raised here; in a worker it would be lost with the process.
        created = run_captured(GoalSource, env, proposer) if self._in_worker else GoalSource(env, proposer)
        #: The error of building the goal source in a worker, re-raised by the curriculum in the main process.
        self._creation_error = created if isinstance(created, WorkerError) else None
        self._goal_source = created if isinstance(created, GoalSource) else None
        self._last_observation: Any = None
        # Set when a VecGoalCurriculum attaches (its "check" call): only it re-raises an error from the info dict.
        self._errors_read = False

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """The env's reset; in a worker read by a curriculum, its error is returned in the info dict
        (:data:`~sb3_vds.common.worker_errors.INFO_KEY`)."""
        if not (self._in_worker and self._errors_read):
            return self.env.reset(**kwargs)
        result = run_captured(lambda: self.env.reset(**kwargs))
        if isinstance(result, WorkerError):
            # A placeholder observation: the curriculum raises the error before anything reads it.
            return self.observation_space.sample(), {INFO_KEY: result}
        self._last_observation = result[0]
        return result

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """The env's step; in a worker read by a curriculum, its error is returned in the info dict, the episode
        going on."""
        if not (self._in_worker and self._errors_read):
            return self.env.step(action)
        result = run_captured(self.env.step, action)
        if isinstance(result, WorkerError):
            return self._last_observation, 0.0, False, False, {INFO_KEY: result}
        self._last_observation = result[0]
        return result

    def _source(self) -> GoalSource:
        if self._goal_source is None:
            assert self._creation_error is not None
            raise self._creation_error.to_exception("CurriculumGoalWrapper")
        return self._goal_source

    def sample_goals(self, n: int, seed: int | np.random.Generator) -> np.ndarray:
        """Draw ``n`` candidates from the env's goal distribution (see :meth:`GoalSource.sample`).

        :param n: number of candidates
        :param seed: a seed for a fresh generator, or a generator to draw from
        :return: candidates ``(n, goal_dim)``
        """
        return self._source().sample(n, seed)

    def set_goal(self, goal: np.ndarray) -> dict[str, np.ndarray] | None:
        """Set the running episode's goal (see :meth:`GoalSource.set_goal`).

        :param goal: one goal ``(goal_dim,)``
        :return: the new start observation if the start moved, else None
        """
        return self._source().set_goal(goal)

    def curriculum_call(self, name: str, *args: Any) -> Any:
        """Call ``sample_goals`` or ``set_goal`` for a curriculum in another process, returning errors.

        An exception would kill a ``SubprocVecEnv`` worker and reach the main process as a bare ``EOFError``:
        it comes back as a :class:`~sb3_vds.common.worker_errors.WorkerError`, which the curriculum re-raises.

        :param name: ``"sample_goals"``, ``"set_goal"``, ``"check"`` (the error of building the wrapper, or None),
            ``"goal_setter"`` (how goals are set, :attr:`GoalSource.goal_setter`), ``"goal_map"`` (the family's
            :func:`builtin_goal_map`) or ``"compute_reward"`` (the goal check's, :meth:`GoalSource.compute_reward`)
        :param args: the call's arguments
        :return: the call's result, or the error it raised
        """
        if name == "check":
            self._errors_read = True
            return self._creation_error
        if name == "goal_setter":
            return run_captured(lambda: self._source().goal_setter)
        if name == "goal_map":
            return run_captured(builtin_goal_map, self.env)
        if name == "compute_reward":
            return run_captured(lambda: self._source().compute_reward(*args))
        if name not in ("sample_goals", "set_goal"):
            return WorkerError("ValueError", f"curriculum_call: unknown call {name!r}.", "")
        return run_captured(getattr(self, name), *args)


def _in_worker_process() -> bool:
    """Whether this is a child process (a ``SubprocVecEnv`` worker), where a raised error would be lost."""
    import multiprocessing

    return multiprocessing.parent_process() is not None


#: 0.5's names of the proposer type and of the built-in proposers, with a warning until 0.7.
__getattr__ = renamed_names(
    __name__, {"CandidateSampler": "GoalProposer", "builtin_candidate_sampler": "builtin_proposer"}, globals()
)
