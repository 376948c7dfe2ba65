"""``VecGoalCurriculum``: a vec-env wrapper that chooses every training episode's goal through a selector."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_vds.common._validation import check_int
from sb3_vds.common.worker_errors import raise_info_errors, raise_worker_error
from sb3_vds.curricula.selectors import GoalSelector, UniformGoalSelector
from sb3_vds.envs.goal_checks import check_candidates
from sb3_vds.envs.goal_sources import CandidateSampler, GoalSource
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
    """Choose each training episode's goal among candidates from the env's own goal distribution.

    At every episode start (the first ``reset()`` and SB3's auto-resets inside ``step()``), each starting
    env proposes ``n_candidates`` goals from its own goal distribution, the selector scores them from the start
    observation, one goal is drawn with probability proportional to the score, set in the env (so rewards
    and ``info["is_success"]`` follow it) and written into the observation the algorithm receives (with the
    start too, when the env's start rule made it re-draw the start for that goal). The terminal observation of
    the finished episode keeps its old goal. With the default :class:`~sb3_vds.curricula.selectors.UniformGoalSelector`
    this is plain HER; a :class:`~sb3_vds.VDSCallback` plugs in the value-disagreement selector at training start.

    :param venv: the vec env (``DummyVecEnv``, or ``SubprocVecEnv`` whose envs have ``sample_goals`` and
        ``set_goal``: the mazes do, other envs get them from :class:`~sb3_vds.CurriculumGoalWrapper`)
    :param selector: scores the candidates and selects one; uniform by default
    :param n_candidates: N, candidates per episode start (paper: 1000); a ``VDSCallback`` given its own
        ``n_candidates`` replaces it when training starts
    :param candidate_sampler: ``fn(env, n, rng) -> goals`` proposing candidates for goal envs sb3_vds does not
        know (``DummyVecEnv``)
    :param seed: seed of the curriculum's generator (default: the wrapped env's pending seed, if any); the
        model's seed replaces it (SB3 calls ``env.seed``)
    """

    def __init__(
        self,
        venv: VecEnv,
        selector: GoalSelector | None = None,
        n_candidates: int = 1000,
        candidate_sampler: CandidateSampler | None = None,
        seed: int | None = None,
    ) -> None:
        if not isinstance(venv, VecEnv):
            raise TypeError(
                f"VecGoalCurriculum wraps a vec env, got {type(venv).__name__}: "
                "use VecGoalCurriculum(make_vec_env(env_id, n_envs=2)) or VecGoalCurriculum(DummyVecEnv([lambda: env]))."
            )
        check_goal_observation_space(venv)
        if selector is not None and not callable(getattr(selector, "select", None)):
            raise TypeError(
                f"VecGoalCurriculum: selector must be a GoalSelector (e.g. sb3_vds.UniformGoalSelector()), "
                f"got {type(selector).__name__}."
            )
        if candidate_sampler is not None and not callable(candidate_sampler):
            raise TypeError(
                f"VecGoalCurriculum: candidate_sampler must be a callable fn(env, n, rng) -> goals (n, goal_dim), "
                f"got {type(candidate_sampler).__name__}."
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
        self.selector: GoalSelector = selector if selector is not None else UniformGoalSelector()
        self.n_candidates = n_candidates
        if seed is None:
            # make_vec_env(..., seed=s) leaves [s, s + 1, ...] for the first reset: derive the curriculum's
            # stream from it too, so that a seeded vec env gives the same goals without a model.
            pending = getattr(layer, "_seeds", None)
            seed = pending[0] if pending and pending[0] is not None else None
        self._rng = np.random.default_rng(None if seed is None else [seed, 0x5653])
        self._sources = self._make_sources(layer, candidate_sampler)
        warn_unless_seeded(layer, stacklevel=2)
        #: The goal of every episode that took at least one step, in order (for analysis; not saved). A goal enters
        #: it at its episode's first action, so a goal chosen at the end of ``learn`` is not counted (:meth:`pending_goals`).
        self.chosen_goals: list[np.ndarray] = []
        # Goals chosen for episodes that have not taken an action yet, per env index.
        self._unplayed: dict[int, np.ndarray] = {}
        self._pending_stats: list[dict[str, float]] = []
        #: Wall-clock seconds spent drawing candidates, scoring them and setting goals (IPC included).
        self.timings = {"candidates": 0.0, "scoring": 0.0, "set_goal": 0.0}
        #: How many times ``reset()`` ran, and whether no step followed the last one: a callback tells a ``learn()``
        #: that reset the envs from one that went on with the episodes under way.
        self.resets = 0
        self.just_reset = False
        #: Leave the goals of episodes begun at an auto-reset to :meth:`choose_deferred_goals` (a callback calls it
        #: right before their first action, after SB3's training in between); ``reset()`` always chooses at once.
        self.defer_choice = False
        #: Proposes the candidates instead of the envs' own goal distributions (MEGA: the buffer's achieved goals):
        #: ``fn(indices, n, rng) -> (len(indices), n, goal_dim)`` for the starting envs ``indices``; None: the envs'.
        self.proposer: Callable[[np.ndarray, int, np.random.Generator], np.ndarray] | None = None
        #: The goals the starting envs drew themselves (their start observations' ``desired_goal``, flattened per
        #: env), set before each choice, at a reset as at an auto-reset: what a proposer may offer among its
        #: candidates (OMEGA's kept goal). ``(len(indices), goal_dim)``; None before the first choice.
        self.own_goals: np.ndarray | None = None
        # The observation of the step whose auto-reset episodes wait for their goals, and their env indices.
        self._deferred: tuple[dict[str, np.ndarray], np.ndarray] | None = None

    @property
    def n_candidates(self) -> int:
        """N, candidate goals drawn per episode start."""
        return self._n_candidates

    @n_candidates.setter
    def n_candidates(self, value: int) -> None:
        self._n_candidates = check_int("VecGoalCurriculum", "n_candidates", value, 1, 1000)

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

    def _make_sources(self, base: VecEnv, candidate_sampler: CandidateSampler | None) -> list[Any]:
        if isinstance(base, DummyVecEnv):
            return [GoalSource(env, candidate_sampler) for env in base.envs]
        if candidate_sampler is not None:
            raise ValueError(
                f"candidate_sampler= only works with DummyVecEnv; with {type(base).__name__}, pass it to the env wrapper: "
                "make_vec_env(..., wrapper_class=CurriculumGoalWrapper, wrapper_kwargs=dict(candidate_sampler=fn))."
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
        self.resets += 1
        self.just_reset = True
        self._choose_goals(obs, np.arange(self.num_envs))  # type: ignore[arg-type]
        return obs

    def choose_deferred_goals(self, *copies: dict[str, np.ndarray] | None) -> int:
        """Choose the goals that ``step`` left to this call (:attr:`defer_choice`), now.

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
            # Stepped outside learn() (VDSCallback chooses them there): the observation acted on showed the
            # env's own goals, so those episodes keep them.
            obs, indices = self._deferred
            self._deferred = None
            warnings.warn(
                "VecGoalCurriculum: stepped before the deferred goals were chosen (defer_choice=True outside learn()): "
                "those episodes keep the env's own goals; call choose_deferred_goals() before stepping.",
                UserWarning,
                stacklevel=2,
            )
            for index in indices:
                self._unplayed[int(index)] = np.array(obs["desired_goal"][index], copy=True)
        self.chosen_goals += [self._unplayed[index] for index in sorted(self._unplayed)]
        self._unplayed = {}
        self.just_reset = False
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step; envs that auto-reset get their new episode's goal (``terminal_observation`` keeps the old one)."""
        try:
            obs, rewards, dones, infos = self.venv.step_wait()
        except _WORKER_DIED as error:
            raise _worker_died("step()", self.venv) from error
        raise_info_errors(infos, "step()")
        starting = np.flatnonzero(dones)
        if len(starting) > 0 and self.defer_choice:
            self._deferred = (obs, starting)  # type: ignore[assignment]
        elif len(starting) > 0:
            self._choose_goals(obs, starting)  # type: ignore[arg-type]
        return obs, rewards, dones, infos

    def _choose_goals(self, obs: dict[str, np.ndarray], indices: np.ndarray) -> None:
        start = time.perf_counter()
        self.own_goals = np.array(obs["desired_goal"][indices], dtype=np.float64).reshape(len(indices), -1)
        if self.proposer is None:
            seeds = self._rng.integers(2**63, size=len(indices))
            candidates = np.stack(
                [self._sources[i].sample(self.n_candidates, int(seed)) for i, seed in zip(indices, seeds, strict=True)]
            )
        else:
            candidates = np.asarray(self.proposer(indices, self.n_candidates, self._rng))
            goal_shape = obs["desired_goal"].shape[1:]
            if candidates.shape != (len(indices), self.n_candidates, int(np.prod(goal_shape))):
                raise ValueError(
                    f"VecGoalCurriculum.proposer must return candidates of shape (n_starting_envs={len(indices)}, "
                    f"n_candidates={self.n_candidates}, goal_dim={int(np.prod(goal_shape))}), got {candidates.shape}."
                )
        start_obs = {key: np.asarray(value)[indices] for key, value in obs.items()}
        sampled = time.perf_counter()
        chosen = self.selector.select(start_obs, candidates, self._rng)
        goals = candidates[np.arange(len(indices)), chosen]
        scored = time.perf_counter()
        for i, goal in zip(indices, goals, strict=True):
            moved_start = self._sources[i].set_goal(goal)
            if moved_start is not None:
                # The env re-drew the start for this goal (gymnasium-robotics mazes' start rule).
                for key, value in moved_start.items():
                    obs[key][i] = value
            obs["desired_goal"][i] = goal
            # Replaces a goal chosen for env i whose episode never took a step (a reset before any action).
            self._unplayed[int(i)] = np.array(goal, copy=True)
        self.timings["candidates"] += sampled - start
        self.timings["scoring"] += scored - sampled
        self.timings["set_goal"] += time.perf_counter() - scored
        distances = np.linalg.norm(
            start_obs["achieved_goal"].reshape(len(indices), -1) - goals.reshape(len(indices), -1), axis=1
        )
        for distance in distances:
            self._pending_stats.append({"goal_distance": float(distance), **self.selector.last_stats})

    def pop_goal_stats(self) -> list[dict[str, float]]:
        """Statistics of the goals chosen since the last call (distance from the start, selector statistics)."""
        stats, self._pending_stats = self._pending_stats, []
        return stats

    def get_curriculum_state(self) -> dict[str, Any]:
        """What a resumed run needs to continue the same goal sequence: the generator state and N.

        :return: a picklable state for :meth:`set_curriculum_state`
        """
        return {"rng_state": self._rng.bit_generator.state, "n_candidates": self.n_candidates}

    def set_curriculum_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_curriculum_state`'s output.

        :param state: the saved state
        """
        self._rng.bit_generator.state = state["rng_state"]
        self.n_candidates = int(state["n_candidates"])


def find_curriculum(env: VecEnv | None, needed_by: str = "VDSCallback") -> VecGoalCurriculum:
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
