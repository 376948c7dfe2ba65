"""``VecGoalCurriculum``: a vec-env wrapper that sets every training episode's goal, as its curriculum chooses it."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_vds._deprecation import renamed_argument
from sb3_vds.common._validation import check_bool, check_int
from sb3_vds.common.worker_errors import raise_info_errors, raise_worker_error
from sb3_vds.curricula.base import Curriculum, GoalChoice, UniformCurriculum
from sb3_vds.envs.goal_checks import check_candidates, describe_goal
from sb3_vds.envs.goal_sources import GoalProposer, GoalSource
from sb3_vds.envs.seeded_resets import warn_unless_seeded

#: What a SubprocVecEnv worker's death looks like in the main process.
_WORKER_DIED = (EOFError, ConnectionError, BrokenPipeError)


def _worker_died(call: str, venv: VecEnv) -> RuntimeError:
    return RuntimeError(
        f"A {type(venv).__name__} worker process died during {call}: the real error is the traceback printed in its "
        "stderr above. To get it raised in this process, build the vec env with vec_env_cls=DummyVecEnv, or wrap each "
        "env in sb3_vds.CurriculumGoalWrapper (make_vec_env(..., wrapper_class=CurriculumGoalWrapper)), which sends "
        "the errors of the env's step/reset and of sample_goals/set_goal back here."
    )


GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class _RemoteGoalSource:
    """Candidate drawing and goal setting for env ``index`` of a multi-process vec env (``env_method``)."""

    def __init__(self, venv: VecEnv, index: int) -> None:
        self.venv = venv
        self.index = index
        # CurriculumGoalWrapper returns its errors instead of dying; an env's own methods cannot.
        self._captured = bool(venv.has_attr("curriculum_call"))
        spaces = getattr(venv.observation_space, "spaces", {})
        self._goal_space = spaces.get("desired_goal")
        if self._captured:
            self._call("check")

    def _call(self, name: str, *args: Any) -> Any:
        call = f"{name} of env {self.index}"
        try:
            if self._captured:
                result = self.venv.env_method("curriculum_call", name, *args, indices=[self.index])[0]
                return raise_worker_error(result, call)
            return self.venv.env_method(name, *args, indices=[self.index])[0]
        except _WORKER_DIED as error:
            raise _worker_died(call, self.venv) from error

    def sample(self, n: int, seed: int) -> np.ndarray:
        # The protocol's sample_goals(n, rng) takes a generator (picklable; the same draws as in a DummyVecEnv).
        goals = self._call("sample_goals", n, np.random.default_rng(seed))
        if self._captured:
            return np.asarray(goals)  # checked in the worker, walls included
        return check_candidates(goals, n, self._goal_space, f"sample_goals of env {self.index}")

    def set_goal(self, goal: np.ndarray) -> dict[str, np.ndarray] | None:
        return self._call("set_goal", goal)

    @property
    def goal_setter(self) -> str:
        if self._captured:
            return str(self._call("goal_setter"))
        return f"set_goal of env {self.index}"

    def compute_reward(self, achieved: np.ndarray, desired: np.ndarray, info: Any) -> Any:
        if not self.venv.has_attr("compute_reward"):
            return None
        # Through CurriculumGoalWrapper an error comes back (one goal, else a batch of one, as in-process); without
        # it the worker calls the env's own method for one goal, and an error there ends it (the message says so).
        return self._call("compute_reward", achieved, desired, info)


#: Goal checks (:class:`VecGoalCurriculum`'s ``check_goals``): every env's first episodes with a goal set, then one
#: episode in :data:`GOAL_CHECK_EVERY`.
GOAL_CHECK_FIRST = 3
GOAL_CHECK_EVERY = 50


def check_goal_observation_space(venv: VecEnv) -> None:
    """Raise a ValueError naming the missing keys unless ``venv`` has goal-conditioned dict observations."""
    spaces = getattr(venv.observation_space, "spaces", None)
    if not isinstance(spaces, dict):
        got = type(venv.observation_space).__name__
        raise ValueError(f"VecGoalCurriculum needs a goal-conditioned env with Dict observations {GOAL_KEYS}, got {got}.")
    missing = [key for key in GOAL_KEYS if key not in spaces]
    if missing:
        raise ValueError(f"VecGoalCurriculum needs a goal-conditioned env: its Dict observation space lacks {missing}.")
    achieved, desired = spaces["achieved_goal"].shape, spaces["desired_goal"].shape
    if achieved != desired:
        raise ValueError(
            f"VecGoalCurriculum needs achieved_goal and desired_goal of one shape (a goal is compared with what was "
            f"achieved), got {achieved} and {desired}: give the env's observation space equal goal shapes."
        )


class VecGoalCurriculum(VecEnvWrapper):
    """Set each training episode's goal, as the curriculum chooses it among candidate goals.

    At every episode start (the first ``reset()`` and SB3's auto-resets inside ``step()``), the curriculum
    (:class:`~sb3_vds.curricula.base.Curriculum`) proposes candidates, or leaves them to the starting envs' own goal
    distributions (:attr:`n_candidates` per env), and selects one per env; the goal is set in the env (so rewards
    and ``info["is_success"]`` follow it) and written into the observation the algorithm receives (with the start
    too, when the env's start rule made it re-draw the start for that goal). The terminal observation of the
    finished episode keeps its old goal. The default curriculum, uniform goals, is plain HER; a curriculum's
    callback (:class:`~sb3_vds.VDSCallback`, :class:`~sb3_vds.MEGACallback`) builds its curriculum when training
    starts and hands it over with :meth:`use`.

    :param venv: the vec env (``DummyVecEnv``, or ``SubprocVecEnv`` whose envs have ``sample_goals`` and
        ``set_goal``: the mazes do, other envs get them from :class:`~sb3_vds.CurriculumGoalWrapper`)
    :param curriculum: the curriculum, for one that needs no model; default: uniform goals among ``n_candidates``
    :param n_candidates: N of the default uniform curriculum (and of a ``VDSCallback`` given none)
    :param proposer: ``fn(env, n, rng) -> goals`` proposing candidates for goal envs sb3_vds does not know
        (``DummyVecEnv``; under ``SubprocVecEnv`` give it to :class:`~sb3_vds.CurriculumGoalWrapper`)
    :param seed: seed of the curriculum's generator (default: the wrapped env's pending seed, if any); the
        model's seed replaces it (SB3 calls ``env.seed``)
    :param check_goals: check that a goal set took effect: after the first step of each env's first
        :data:`GOAL_CHECK_FIRST` episodes, then of one episode in :data:`GOAL_CHECK_EVERY`, the env's observation must
        show the goal set as its ``desired_goal`` and its reward must be ``compute_reward`` for that goal (with sparse
        rewards, -1 for both a stale and the new goal far from the start, only the observation tells them apart); a
        mismatch raises a RuntimeError naming the env and how the goal was set. False for an env that changes its goal
        within an episode on purpose.
    :param selector: deprecated: pass ``curriculum``
    :param candidate_sampler: the deprecated name of ``proposer``
    """

    def __init__(
        self,
        venv: VecEnv,
        curriculum: Curriculum | None = None,
        n_candidates: int = 1000,
        proposer: GoalProposer | None = None,
        seed: int | None = None,
        selector: Any = None,
        check_goals: bool = True,
        candidate_sampler: GoalProposer | None = None,
    ) -> None:
        proposer = renamed_argument("VecGoalCurriculum", "candidate_sampler", "proposer", candidate_sampler, proposer)
        if selector is not None:
            from sb3_vds.curricula.selectors import SelectorCurriculum

            warnings.warn(
                "VecGoalCurriculum(selector=...) is deprecated (removed in 0.7): pass curriculum=..., a "
                "sb3_vds.curricula.base.Curriculum (a WeightedCurriculum for scores).",
                DeprecationWarning,
                stacklevel=2,
            )
            curriculum = SelectorCurriculum(selector, n_candidates)
        if not isinstance(venv, VecEnv):
            raise TypeError(
                f"VecGoalCurriculum wraps a vec env, got {type(venv).__name__}: "
                "use VecGoalCurriculum(make_vec_env(env_id, n_envs=2)) or VecGoalCurriculum(DummyVecEnv([lambda: env]))."
            )
        check_goal_observation_space(venv)
        if curriculum is not None and not isinstance(curriculum, Curriculum):
            raise TypeError(
                f"VecGoalCurriculum: curriculum must be a sb3_vds.curricula.base.Curriculum (e.g. UniformCurriculum()), "
                f"got {type(curriculum).__name__}: VDS and MEGA build theirs from the model, pass callback=VDSCallback() "
                "to model.learn instead."
            )
        if proposer is not None and not callable(proposer):
            raise TypeError(
                f"VecGoalCurriculum: proposer must be a callable fn(env, n, rng) -> goals (n, *goal_shape), "
                f"got {type(proposer).__name__}."
            )
        if seed is not None:
            seed = check_int("VecGoalCurriculum", "seed", seed, 0, 0)
        layer: VecEnv = venv
        while isinstance(layer, VecEnvWrapper):
            if isinstance(layer, VecNormalize):
                raise ValueError(
                    "VecGoalCurriculum must wrap the env before VecNormalize (VecNormalize(VecGoalCurriculum(venv)), with "
                    "norm_obs=False when a VDSCallback scores the goals): "
                    "it writes raw goals into the observations."
                )
            layer = layer.venv
        super().__init__(venv)
        self._default_n_candidates = check_int("VecGoalCurriculum", "n_candidates", n_candidates, 1, 1000)
        self._curriculum: Curriculum = curriculum if curriculum is not None else UniformCurriculum(n_candidates)
        if seed is None:
            # make_vec_env(..., seed=s) leaves [s, s + 1, ...] for the first reset: derive the curriculum's
            # stream from it too, so that a seeded vec env gives the same goals without a model.
            pending = getattr(layer, "_seeds", None)
            seed = pending[0] if pending and pending[0] is not None else None
        self._rng = np.random.default_rng(None if seed is None else [seed, 0x5653])
        self._sources = self._make_sources(layer, proposer)
        warn_unless_seeded(layer, stacklevel=2)
        #: The goal of every episode that took at least one step, in order (for analysis; not saved). A goal enters
        #: it at its episode's first action, so a goal chosen at the end of ``learn`` is not counted (:meth:`pending_goals`).
        self.chosen_goals: list[np.ndarray] = []
        # Goals chosen for episodes that have not taken an action yet, per env index.
        self._unplayed: dict[int, np.ndarray] = {}
        self._pending_stats: list[dict[str, float]] = []
        #: Wall-clock seconds spent drawing candidates, scoring them and setting goals (IPC included).
        self.timings = {"candidates": 0.0, "scoring": 0.0, "set_goal": 0.0}
        self._resets = 0
        self._just_reset = False
        self._reset_goals: np.ndarray | None = None
        # The observation of the step whose auto-reset episodes wait for their goals, and their env indices.
        self._deferred: tuple[dict[str, np.ndarray], np.ndarray] | None = None
        self.check_goals = check_bool("VecGoalCurriculum", "check_goals", check_goals)
        # Goals set per env, and the goals to check at the next step (env index -> goal).
        self._goals_set = np.zeros(self.num_envs, dtype=np.int64)
        self._to_check: dict[int, np.ndarray] = {}
        #: How many goals were checked (observation and reward after their episode's first step).
        self.goals_checked = 0

    @property
    def curriculum(self) -> Curriculum:
        """The curriculum that chooses the goals (:meth:`use` hands it over)."""
        return self._curriculum

    @property
    def n_candidates(self) -> int:
        """N, the curriculum's candidate goals per episode start."""
        return self._curriculum.n_candidates

    @property
    def default_n_candidates(self) -> int:
        """The ``n_candidates`` this wrapper was built with (a ``VDSCallback`` given none takes it)."""
        return self._default_n_candidates

    @property
    def resets(self) -> int:
        """How many times ``reset()`` ran (a callback tells a ``learn()`` that reset the envs from one that went on)."""
        return self._resets

    @property
    def just_reset(self) -> bool:
        """Whether no step followed the last ``reset()``."""
        return self._just_reset

    @property
    def reset_goals(self) -> np.ndarray | None:
        """The goals the envs drew themselves at the last ``reset()``, before the curriculum chose, ``(n_envs, ...)``."""
        return self._reset_goals

    def use(self, curriculum: Curriculum) -> None:
        """Choose the goals with ``curriculum`` from now on: how a curriculum's callback hands over the curriculum it
        built (once, at its first attachment; again after ``model.set_env``).

        :param curriculum: the curriculum
        """
        if not isinstance(curriculum, Curriculum):
            raise TypeError(f"VecGoalCurriculum.use needs a Curriculum, got {type(curriculum).__name__}.")
        self._curriculum = curriculum

    def draw_env_goals(self, n: int, seed: int, index: int = 0) -> np.ndarray:
        """``n`` goals from env ``index``'s own goal distribution, the one uniform goals draw from (its proposer).

        :param n: number of goals
        :param seed: seed of the draw's generator
        :param index: the env
        :return: goals ``(n, *goal_shape)``
        """
        return np.asarray(self._sources[index].sample(n, int(seed)))

    def pending_goals(self) -> np.ndarray:
        """Goals chosen for episodes that have not taken an action yet (not in :attr:`chosen_goals`).

        They join :attr:`chosen_goals` at the next ``step``. A run that stops now (the end of ``learn``, or a
        checkpoint resumed from) never plays them: the resumed ``learn`` resets the envs and chooses new goals,
        so ``chosen_goals`` as saved at a checkpoint is exact; a resume restores it as saved.

        :return: goals ``(n_pending, goal_dim)``, in env order (empty before the first reset)
        """
        shape = self.observation_space.spaces["desired_goal"].shape  # type: ignore[attr-defined]
        if not self._unplayed:
            return np.zeros((0, *(shape or ())))
        return np.stack([self._unplayed[i] for i in sorted(self._unplayed)])

    def _make_sources(self, base: VecEnv, proposer: GoalProposer | None) -> list[Any]:
        if isinstance(base, DummyVecEnv):
            return [GoalSource(env, proposer) for env in base.envs]
        if proposer is not None:
            raise ValueError(
                f"proposer= only works with DummyVecEnv; with {type(base).__name__}, pass it to the env wrapper: "
                "make_vec_env(..., wrapper_class=CurriculumGoalWrapper, wrapper_kwargs=dict(proposer=fn))."
            )
        if not (base.has_attr("sample_goals") and base.has_attr("set_goal")):
            raise ValueError(
                f"With {type(base).__name__}, each env must draw candidates and set goals in its own process: build it with "
                "make_vec_env(env_id, n_envs, vec_env_cls=SubprocVecEnv, wrapper_class=sb3_vds.CurriculumGoalWrapper)."
            )
        return [_RemoteGoalSource(base, i) for i in range(base.num_envs)]

    def seed(self, seed: int | None = None) -> Any:
        """Seed the curriculum's generator (and the wrapped envs), as SB3 does with the model's seed.

        :param seed: the seed; None leaves the curriculum's generator as it is
        :return: what the wrapped vec env's ``seed`` returns
        """
        if seed is not None:
            # Its own stream, derived from the model's seed: same seed, same goal sequence.
            self._rng = np.random.default_rng([seed, 0x5653])
        return self.venv.seed(seed)

    def reset(self) -> VecEnvObs:
        """Reset all envs and choose every env's goal."""
        try:
            obs = self.venv.reset()
        except _WORKER_DIED as error:
            raise _worker_died("reset()", self.venv) from error
        raise_info_errors(getattr(self.venv, "reset_infos", None), "reset()")
        self._deferred = None
        self._to_check = {}
        self._resets += 1
        self._just_reset = True
        self._reset_goals = np.array(obs["desired_goal"], copy=True)  # type: ignore[call-overload,index]
        self._choose_goals(obs, np.arange(self.num_envs))  # type: ignore[arg-type]
        return obs

    def choose_deferred_goals(self, *copies: dict[str, np.ndarray] | None) -> int:
        """Choose the goals that ``step`` left to this call (a deferred curriculum's), now.

        The goals, and the starts that a goal moved, are written into that step's observation arrays in place
        (SB3's ``model._last_obs``, which the policy acts on next) and into ``copies`` of it (a
        ``VecNormalize(norm_obs=False)`` above hands SB3 a copy).

        :param copies: other observation dicts of the same step to update alike (None: skipped)
        :return: the number of goals chosen
        """
        if self._deferred is None:
            return 0
        obs, indices = self._deferred
        self._deferred = None
        self._choose_goals(obs, indices)
        for copy in copies:
            if copy is not None and copy is not obs:
                for key, value in obs.items():
                    copy[key][indices] = value[indices]
        return len(indices)

    def step_async(self, actions: np.ndarray) -> None:
        """Send the actions; the episodes they start count their goals in :attr:`chosen_goals` from now on.

        :param actions: one action per env
        """
        if self._deferred is not None:
            # Stepped outside learn() (the curriculum's callback chooses them there): the observation acted on showed the
            # env's own goals, so those episodes keep them.
            obs, indices = self._deferred
            self._deferred = None
            warnings.warn(
                "VecGoalCurriculum: stepped before the deferred goals were chosen (a curriculum that chooses after training, "
                "outside learn()): "
                "those episodes keep the env's own goals; call choose_deferred_goals() before stepping.",
                UserWarning,
                stacklevel=2,
            )
            for index in indices:
                self._unplayed[int(index)] = np.array(obs["desired_goal"][index], copy=True)
        self.chosen_goals += [self._unplayed[index] for index in sorted(self._unplayed)]
        self._unplayed = {}
        self._just_reset = False
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step; envs that auto-reset get their new episode's goal (``terminal_observation`` keeps the old one)."""
        try:
            obs, rewards, dones, infos = self.venv.step_wait()
        except _WORKER_DIED as error:
            raise _worker_died("step()", self.venv) from error
        except ValueError as error:
            # DummyVecEnv stores each env's reward into a float array: a reward that is not one number fails there.
            if "setting an array element with a sequence" not in str(error):
                raise
            raise ValueError(_bad_reward_message(self.venv, "a sequence")) from error
        raise_info_errors(infos, "step()")
        reset_infos = getattr(self.venv, "reset_infos", None)
        if reset_infos is not None and np.any(dones):
            # An auto-reset's info goes to reset_infos, not infos (SB3): its error must not leave a placeholder start.
            raise_info_errors([reset_infos[i] if done else {} for i, done in enumerate(dones)], "auto-reset after step()")
        if np.shape(rewards) != (self.num_envs,):
            raise ValueError(_bad_reward_message(self.venv, f"shape {np.shape(rewards)[1:]} per env"))
        if self._to_check:
            checks, self._to_check = self._to_check, {}
            self._check_goals_took_effect(checks, obs, rewards, dones, infos)  # type: ignore[arg-type]
        starting = np.flatnonzero(dones)
        if len(starting) > 0 and self._curriculum.deferred:
            self._deferred = (obs, starting)  # type: ignore[assignment]
        elif len(starting) > 0:
            self._choose_goals(obs, starting)  # type: ignore[arg-type]
        return obs, rewards, dones, infos

    def _choose_goals(self, obs: dict[str, np.ndarray], indices: np.ndarray) -> None:
        start = time.perf_counter()
        goal_shape = obs["desired_goal"].shape[1:]
        choice = GoalChoice(
            observations={key: np.asarray(value)[indices] for key, value in obs.items()},
            env_goals=np.array(obs["desired_goal"][indices], copy=True),
            env_indices=np.asarray(indices),
        )
        curriculum = self._curriculum
        proposed = curriculum.propose(choice, self._rng)
        if proposed is None:
            seeds = self._rng.integers(2**63, size=len(indices))
            candidates = np.stack(
                [self._sources[i].sample(curriculum.n_candidates, int(seed)) for i, seed in zip(indices, seeds, strict=True)]
            )
        else:
            candidates = np.asarray(proposed)
            if candidates.ndim < 2 or len(candidates) != len(indices) or np.prod(candidates.shape[2:]) != np.prod(goal_shape):
                raise ValueError(
                    f"{type(curriculum).__name__}.propose must return candidates of shape (n_starting_envs={len(indices)}, "
                    f"n_candidates, *goal_shape={goal_shape}), got {candidates.shape}."
                )
            # Flat goals (MEGA's achieved goals as vectors) in the goal's own shape, as the envs' candidates are.
            candidates = candidates.reshape(len(indices), candidates.shape[1], *goal_shape)
        sampled = time.perf_counter()
        selection = curriculum.select(choice, candidates, self._rng)
        chosen = np.asarray(selection.chosen)
        if chosen.shape != (len(indices),) or np.any(chosen < 0) or np.any(chosen >= candidates.shape[1]):
            raise ValueError(
                f"{type(curriculum).__name__}.select must return one candidate index in [0, {candidates.shape[1]}) per "
                f"starting env ({len(indices)}), got {chosen!r}."
            )
        goals = candidates[np.arange(len(indices)), chosen]
        scored = time.perf_counter()
        for i, goal in zip(indices, goals, strict=True):
            moved_start = self._sources[i].set_goal(goal)
            if moved_start is not None:
                # The env re-drew the start for this goal (gymnasium-robotics mazes' start rule).
                for key, value in moved_start.items():
                    obs[key][i] = value
            obs["desired_goal"][i] = np.reshape(goal, goal_shape)
            # Replaces a goal chosen for env i whose episode never took a step (a reset before any action).
            self._unplayed[int(i)] = np.array(goal, copy=True)
            count = self._goals_set[i]
            self._goals_set[i] += 1
            if self.check_goals and (count < GOAL_CHECK_FIRST or count % GOAL_CHECK_EVERY == 0):
                self._to_check[int(i)] = np.array(goal, copy=True)
        self.timings["candidates"] += sampled - start
        self.timings["scoring"] += scored - sampled
        self.timings["set_goal"] += time.perf_counter() - scored
        # From the episode's start as the goals left it (a maze may have moved it), in float64 (uint8 image goals).
        starts = np.asarray(obs["achieved_goal"])[indices].reshape(len(indices), -1).astype(np.float64)
        distances = np.linalg.norm(starts - goals.reshape(len(indices), -1).astype(np.float64), axis=1)
        for distance in distances:
            self._pending_stats.append({"goal_distance": float(distance), **selection.stats})

    def _check_goals_took_effect(
        self,
        checks: dict[int, np.ndarray],
        obs: dict[str, np.ndarray],
        rewards: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """After the first step of episodes whose goal was set: the env must report that goal and reward it."""
        for index, goal in checks.items():
            info = infos[index]
            if dones[index]:
                # The step ended the episode: its own observation is the terminal one (the new one is the next episode's).
                if "terminal_observation" not in info:
                    continue
                seen = {key: np.asarray(info["terminal_observation"][key]) for key in ("achieved_goal", "desired_goal")}
            else:
                seen = {key: np.asarray(obs[key][index]) for key in ("achieved_goal", "desired_goal")}
            reported = seen["desired_goal"]
            goal = np.reshape(goal, reported.shape)
            if not _same_goal(reported, goal):
                raise RuntimeError(
                    self._not_taken(index, goal, f"its next observation's desired_goal is {describe_goal(reported)}")
                )
            # One goal, as the env's own step computes its reward (sb3_vds.envs.goal_sources.reward_for_one_goal).
            expected = self._sources[index].compute_reward(seen["achieved_goal"], goal.astype(reported.dtype), info)
            if expected is not None:
                expected_reward = float(np.asarray(expected, dtype=np.float64).reshape(-1)[0])
                if not np.isclose(float(rewards[index]), expected_reward, rtol=1e-5, atol=1e-6):
                    raise RuntimeError(
                        self._not_taken(
                            index,
                            goal,
                            f"its observation shows the goal, but its reward was {float(rewards[index]) + 0.0:g} where "
                            f"compute_reward for the goal gives {expected_reward:g}",
                        )
                    )
            self.goals_checked += 1

    def _not_taken(self, index: int, goal: np.ndarray, what: str) -> str:
        return (
            f"{_env_name(self.venv, index)} (env {index}) did not take the goal sb3_vds set through "
            f"{self._sources[index].goal_setter}: after the episode's first step, {what}; the goal set was "
            f"{describe_goal(goal)}. Its steps read another copy of the goal: give the env (or a gym wrapper around it) a "
            "set_goal(goal) method that sets the goal its observations and rewards read (see the docs' 'Your own goal env'), "
            "or pass check_goals=False to VecGoalCurriculum if the env changes its goal within an episode on purpose."
        )

    def pop_goal_stats(self) -> list[dict[str, float]]:
        """Statistics of the goals chosen since the last call (distance from the start, selector statistics)."""
        stats, self._pending_stats = self._pending_stats, []
        return stats

    def get_curriculum_state(self) -> dict[str, Any]:
        """What a resumed run needs to continue the same goal sequence: the generator's state (and the curriculum's N,
        which runs of sb3_vds 0.5 restored from it).

        :return: a picklable state for :meth:`set_curriculum_state`
        """
        return {"rng_state": self._rng.bit_generator.state, "n_candidates": self.n_candidates}

    def set_curriculum_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_curriculum_state`'s output.

        :param state: the saved state
        """
        self._rng.bit_generator.state = state["rng_state"]


def _same_goal(reported: np.ndarray, goal: np.ndarray) -> bool:
    """Whether the env reports the goal set, up to the observation's precision (float32 observations round it)."""
    reported = reported.astype(np.float64)
    goal = goal.astype(np.float64)
    return bool(np.allclose(reported, goal, rtol=1e-5, atol=1e-6 * max(1.0, float(np.max(np.abs(goal), initial=0.0)))))


def _env_name(venv: VecEnv, index: int = 0) -> str:
    """The env's id (its spec), else its class name, for messages."""
    try:
        spec = venv.get_attr("spec", indices=[index])[0]
    except AttributeError:
        spec = None
    if getattr(spec, "id", None):
        return str(spec.id)
    base: Any = venv.unwrapped
    if isinstance(base, DummyVecEnv):
        return type(base.envs[index].unwrapped).__name__
    return type(base).__name__


def _bad_reward_message(venv: VecEnv, got: str) -> str:
    name = _env_name(venv)
    return (
        f"{name}: step() returned a reward that is not one number ({got}): a goal env's step returns the float "
        "reward of its one goal (compute_reward's batched form is for HER's relabelling); return float(reward)."
    )


def find_curriculum(env: VecEnv | None, needed_by: str = "find_curriculum") -> VecGoalCurriculum:
    """The ``VecGoalCurriculum`` in a chain of vec-env wrappers, or a ValueError that says how to add it.

    :param env: the model's env
    :param needed_by: what asks, named in the error
    :return: the curriculum wrapper
    """
    layer = env
    while isinstance(layer, VecEnvWrapper):
        if isinstance(layer, VecGoalCurriculum):
            return layer
        layer = layer.venv
    raise ValueError(
        f"{needed_by} needs the model's env to be wrapped in VecGoalCurriculum: "
        "env = VecGoalCurriculum(make_vec_env(env_id, n_envs=2)), then pass that env to the model."
    )
