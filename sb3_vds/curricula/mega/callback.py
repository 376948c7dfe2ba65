"""``MEGACallback``: builds the MEGA or OMEGA curriculum (Pitis et al. 2020) for a model and feeds it.

The curriculum (:class:`~sb3_vds.curricula.mega.curriculum.MEGACurriculum`) proposes achieved goals from the replay
buffer, refits its density on its schedule and selects; the callback builds it with its parts (the density, the
critic's values, the cutoff schedule, the replay-buffer proposer and, for OMEGA, the record of the env's own goals),
tells the cutoff whether each episode's goal was reached, records the env's own goals for OMEGA, and saves the state.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_vds.common._validation import check_bool, check_float, check_int
from sb3_vds.common.rewards import check_return_range, info_success, reward_convention
from sb3_vds.common.rollouts import cover_first_episodes
from sb3_vds.common.sb3_internals import gradient_steps_done
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.mega.achievability import CriticValue, CutoffSchedule, value_offset
from sb3_vds.curricula.mega.curriculum import MEGACurriculum
from sb3_vds.curricula.mega.density import GaussianKDE
from sb3_vds.curricula.mega.replay_goals import (
    GOAL_FILTERS,
    DesiredGoalRecord,
    GoalFilter,
    ReplayGoalProposer,
    check_goal_settable,
    env_goal_map,
    maze_is_free,
)
from sb3_vds.curricula.state import env_signature, read_state
from sb3_vds.curricula.wrapper import VecGoalCurriculum
from sb3_vds.envs.goal_sources import GoalMap

#: The entry of MEGA's state in the model's zip, and the keys it holds.
MEGA_STATE_ENTRY = "mega_curriculum.pt"
MEGA_STATE_KEYS = ("config", "rng_state", "curriculum", "cutoff", "alpha", "fits", "desired_goals", "env")
#: How many of the env's own goals are kept to draw OMEGA's p_dg sample from.
DESIRED_GOAL_RECORD = 10_000


class MEGACallback(CurriculumCallback):
    """MEGA (Pitis et al. 2020, Section 4), or OMEGA (Section 5) with ``omega=True``, as goal curriculum.

    ::

        env = VecGoalCurriculum(make_vec_env("MazeB-v0", n_envs=2))
        model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer)
        model.learn(100_000, callback=MEGACallback())

    At every episode start, ``n_candidates`` achieved goals are drawn from the replay buffer (completed
    episodes only); those whose Q(s0, g, pi(s0, g)) under the model's critic is below the cutoff are excluded
    and the one of lowest achieved-goal density is the episode's goal. Until the buffer holds a completed
    episode, each episode keeps the goal its env drew (as the authors' code does). Behavioural goals are achieved
    goals: see :mod:`sb3_vds.curricula.mega.replay_goals` for where they are valid goals of the env, and
    ``goal_filter`` for where they are not.

    :param omega: OMEGA: keep the env's own desired goal with probability alpha (0 until the first fit)
    :param n_candidates: achieved goals drawn per episode start (MEGA: 100); OMEGA adds the env's own goal
    :param bandwidth: the kernel's bandwidth in z-scored goal units (MEGA: 0.1)
    :param density_samples: achieved goals the density is fitted on (MEGA: 10,000, with replacement)
    :param refit_every: gradient steps between refits of the density: it is refitted right before the first
        goal choice at least this many gradient steps after the last fit. The authors refit at every
        optimisation call, one gradient step of theirs; 1 (default) refits before every choice that follows
        training, which is as fresh for the goals (the cost of both schedules: the MEGA page's Results)
    :param omega_refit_every: gradient steps between OMEGA's fits of p_dg and alpha (OMEGA: every 100
        optimisation calls)
    :param goal_filter: ``goal_filter(goals (k, goal_dim)) -> bools (k,)``, True for achieved goals the env may
        take as its goal, or the name of a built-in filter (:data:`~sb3_vds.curricula.mega.replay_goals.GOAL_FILTERS`:
        ``"goal-box"`` keeps those inside the box of the env's own goals, e.g. Fetch's block on the table); None or
        ``"none"``: the goal space's finite bounds only
    :param goal_map: ``goal_map(goals (k, goal_dim)) -> goals (k, goal_dim)``, turning achieved goals into goals the
        env can take, applied before ``goal_filter``; None: the env family's map
        (:func:`~sb3_vds.envs.goal_sources.builtin_goal_map`: parking's goals at rest; the other shipped families take
        achieved goals as they are)
    :param max_episode_steps: T of the cutoff's floor; None: the env's time limit
    :param step_reward: for dense rewards (highway-env parking), the reward of one step that misses the goal, in the
        env's own scale (negative, e.g. -0.5): the cutoff, stated in steps of missing the goal (from -3, by one),
        compares Q / -step_reward with it. None: sparse rewards, -1/0 or 0/1 (others are refused)
    :param verbose: verbosity
    """

    STATE_ENTRY = MEGA_STATE_ENTRY
    STATE_NAME = "MEGA"
    HANDLE = "mega_callback"
    CARRIED_STATE = "the cutoff, alpha and the generators"
    LOG_PREFIX = "mega"

    def __init__(
        self,
        omega: bool = False,
        n_candidates: int = 100,
        bandwidth: float = 0.1,
        density_samples: int = 10_000,
        refit_every: int = 1,
        omega_refit_every: int = 100,
        goal_filter: GoalFilter | str | None = "none",
        max_episode_steps: int | None = None,
        verbose: int = 0,
        goal_map: GoalMap | None = None,
        step_reward: float | None = None,
    ) -> None:
        super().__init__(verbose)
        self.omega = check_bool("MEGACallback", "omega", omega)
        self.n_candidates = check_int("MEGACallback", "n_candidates", n_candidates, 1, 100)
        self.bandwidth = check_float("MEGACallback", "bandwidth", bandwidth, 0.1, low=0.0, low_open=True)
        self.density_samples = check_int("MEGACallback", "density_samples", density_samples, 1, 10_000)
        self.refit_every = check_int("MEGACallback", "refit_every", refit_every, 1, 1)
        self.omega_refit_every = check_int("MEGACallback", "omega_refit_every", omega_refit_every, 1, 100)
        if isinstance(goal_filter, str):
            if goal_filter not in GOAL_FILTERS:
                raise ValueError(
                    f"MEGACallback: goal_filter={goal_filter!r} is not a built-in filter: use one of {list(GOAL_FILTERS)} "
                    "or a callable goal_filter(goals) -> bools."
                )
            goal_filter = None if goal_filter == "none" else goal_filter
        elif goal_filter is not None and not callable(goal_filter):
            raise TypeError(
                f"MEGACallback: goal_filter must be a callable goal_filter(goals) -> bools or a name of {list(GOAL_FILTERS)}, "
                f"got {type(goal_filter).__name__}."
            )
        #: The filter as given: a callable, a name of GOAL_FILTERS (built from the env when training starts), or None.
        self.goal_filter = goal_filter
        if goal_map is not None and not callable(goal_map):
            raise TypeError(
                f"MEGACallback: goal_map must be a callable goal_map(goals) -> goals, got {type(goal_map).__name__}."
            )
        self.goal_map = goal_map
        if step_reward is not None:
            step_reward = check_float("MEGACallback", "step_reward", step_reward, -0.5, high=0.0, high_open=True)
        self.step_reward = step_reward
        if max_episode_steps is not None:
            max_episode_steps = check_int("MEGACallback", "max_episode_steps", max_episode_steps, 1, 50)
        self.max_episode_steps = max_episode_steps
        self.density = GaussianKDE(self.bandwidth)
        self.cutoff: CutoffSchedule | None = None
        self.desired_goals: DesiredGoalRecord | None = None
        self.curriculum: MEGACurriculum | None = None
        self._offset = 0.0
        self._scale = 1.0
        self._reached = np.zeros(0, dtype=bool)
        # The env's reset count at the last training start: whether the next learn() reset the envs.
        self._resets_seen = 0
        # Seconds of the density fits counted before this process (a resumed run's).
        self._seconds_before = 0.0

    @property
    def update_seconds(self) -> float:  # type: ignore[override]
        """Seconds spent fitting the density (and OMEGA's alpha), a resumed run's earlier ones included."""
        curriculum = getattr(self, "curriculum", None)
        return self._seconds_before + (curriculum.fit_seconds if curriculum is not None else 0.0)

    @update_seconds.setter
    def update_seconds(self, value: float) -> None:
        curriculum = getattr(self, "curriculum", None)
        self._seconds_before = float(value) - (curriculum.fit_seconds if curriculum is not None else 0.0)

    @property
    def alpha(self) -> float:
        """OMEGA's probability of keeping the env's own goal (0 for MEGA)."""
        return self.curriculum.alpha if self.curriculum is not None else 0.0

    @property
    def n_refits(self) -> int:
        """Density refits so far."""
        return self.curriculum.n_refits if self.curriculum is not None else 0

    @property
    def n_omega_fits(self) -> int:
        """OMEGA's fits of alpha so far."""
        return self.curriculum.n_omega_fits if self.curriculum is not None else 0

    # Set-up ------------------------------------------------------------------------------------------

    def _setup(self, model: OffPolicyAlgorithm) -> MEGACurriculum:
        curriculum = self.goal_env
        assert curriculum is not None
        check_return_range(getattr(model.policy, "return_range", None), curriculum, model.gamma)
        cover_first_episodes(model)
        self._check_normalization()
        check_goal_settable(curriculum)
        max_episode_steps = self.max_episode_steps
        if max_episode_steps is None:
            max_episode_steps = getattr(curriculum.get_attr("spec", indices=[0])[0], "max_episode_steps", None)
            if max_episode_steps is None:
                raise ValueError("MEGACallback: the env has no time limit (spec.max_episode_steps): pass max_episode_steps=T.")
        # The cutoff compares Q with returns of sparse rewards (its schedule's -T .. 0 scale).
        needs = (
            "MEGACallback's achievability cutoff reads Q as a sparse return",
            "Pass MEGACallback(step_reward=r) (--step-reward r; r: the env's reward of a step that misses the goal) "
            "to state the cutoff in the env's own scale, use another curriculum (uniform, vds)",
        )
        if self.step_reward is None:
            self._offset, self._scale = value_offset(reward_convention(curriculum, needs), model.gamma), 1.0
        else:
            self._offset, self._scale = 0.0, -self.step_reward
        self.cutoff = CutoffSchedule(model.gamma, int(max_episode_steps))
        goal_space = curriculum.observation_space.spaces["desired_goal"]  # type: ignore[attr-defined]
        assert isinstance(goal_space, (spaces.Box, spaces.MultiBinary))  # check_goal_settable refuses others
        proposer = ReplayGoalProposer(
            lambda: model.replay_buffer,  # type: ignore[arg-type,return-value]
            goal_space,
            maze_is_free(curriculum),
            self._build_goal_filter(curriculum, model.seed),
            self.goal_map if self.goal_map is not None else env_goal_map(curriculum),
        )
        # The proposer raises on anything but a dict-observation buffer: now, not at the first goal choice.
        proposer.has_data()
        self.desired_goals = DesiredGoalRecord(proposer.goal_dim, DESIRED_GOAL_RECORD)
        # Seeded from the model's seed, apart from SB3's own streams and the curriculum's: same seed, same run.
        self._rng = np.random.default_rng(None if model.seed is None else [model.seed, 0x4D454741])
        return MEGACurriculum(
            proposer,
            self.density,
            CriticValue(model.policy),
            self.cutoff,
            self._offset,
            gradient_steps=lambda: gradient_steps_done(model),
            fit_rng=self._rng,
            n_candidates=self.n_candidates,
            omega=self.omega,
            desired_goals=self.desired_goals,
            density_samples=self.density_samples,
            refit_every=self.refit_every,
            omega_refit_every=self.omega_refit_every,
            value_scale=self._scale,
        )

    def _install(self, goal_env: VecGoalCurriculum) -> None:
        super()._install(goal_env)
        self._reached = np.zeros(goal_env.num_envs, dtype=bool)
        self._resets_seen = 0

    def _reattach_summary(self, goal_env: VecGoalCurriculum) -> str:
        name = "OMEGA" if self.omega else "MEGA"
        return f"{name} now chooses the new VecGoalCurriculum's goals from the same replay buffer and density"

    # Training ----------------------------------------------------------------------------------------

    def _on_training_start(self) -> None:
        goal_env = self.goal_env
        assert goal_env is not None and self.desired_goals is not None
        if not goal_env.just_reset or goal_env.resets == self._resets_seen:
            return  # learn(reset_num_timesteps=False) goes on with the episodes under way (or this reset is recorded)
        # learn() has just reset the envs: every episode starts anew, with the env's own goals to record
        # (OMEGA's p_dg counts every episode start, as the auto-resets' in _on_step).
        self._resets_seen = goal_env.resets
        self._reached = np.zeros(goal_env.num_envs, dtype=bool)
        if self.omega and goal_env.reset_goals is not None:
            self.desired_goals.add(goal_env.reset_goals.reshape(goal_env.num_envs, -1))

    def _on_step(self) -> bool:
        assert self.cutoff is not None and self.desired_goals is not None
        dones = np.asarray(self.locals["dones"], dtype=bool)
        successes = np.array([info_success(info) > 0 for info in self.locals["infos"]], dtype=bool)
        # An episode's goal counts as reached if it was reached at any of its steps (MEGA's cutoff schedule).
        self._reached |= successes
        if np.any(dones):
            self.cutoff.record(self._reached[dones])
            self._reached[dones] = False
            if self.omega:
                # The auto-reset episodes' own goals, before the curriculum replaces them (OMEGA's p_dg).
                own = np.asarray(self.locals["new_obs"]["desired_goal"], dtype=np.float64).reshape(len(dones), -1)
                self.desired_goals.add(own[dones])
        return super()._on_step()

    def _on_rollout_end(self) -> None:
        assert self.cutoff is not None
        # The chosen goals' statistics first: the schedule's current cutoff and alpha replace their averages.
        self._log_goal_stats()
        self.logger.record("mega/cutoff", self.cutoff.cutoff * self._scale + self._offset)
        self.logger.record("mega/cutoff_floor", self.cutoff.floor * self._scale + self._offset)
        self.logger.record("mega/alpha", self.alpha)
        self.logger.record("mega/density_refits", self.n_refits, exclude="tensorboard")

    def _build_goal_filter(self, goal_env: VecGoalCurriculum, seed: int | None) -> GoalFilter | None:
        if not isinstance(self.goal_filter, str):
            return self.goal_filter
        # Its own stream (from the model's seed): a named filter leaves the callback's and the curriculum's as they are.
        return GOAL_FILTERS[self.goal_filter](goal_env, np.random.default_rng(None if seed is None else [seed, 0x46494C54]))

    # Save / load -------------------------------------------------------------------------------------

    def _config(self) -> dict[str, Any]:
        return {
            "omega": self.omega,
            "n_candidates": self.n_candidates,
            "bandwidth": self.bandwidth,
            "density_samples": self.density_samples,
            "refit_every": self.refit_every,
            "omega_refit_every": self.omega_refit_every,
            # A callable cannot be saved: MEGACallback.load asks for it again (see _check_config); a name can.
            "goal_filter": self.goal_filter if isinstance(self.goal_filter, str) else None,
            "goal_map": None,
            "max_episode_steps": self.max_episode_steps,
            "step_reward": self.step_reward,
        }

    def get_state(self) -> dict[str, Any]:
        """Everything a resumed run needs: the configuration, the cutoff schedule, alpha, the fit schedule, the
        recorded desired goals and the generators of the callback and of the curriculum (the density is refitted
        from the restored replay buffer)."""
        if self.cutoff is None or self.curriculum is None or self.goal_env is None or self.desired_goals is None:
            raise RuntimeError("MEGACallback has no state before training started (call model.learn first).")
        config = self._config()
        config["custom_goal_filter"] = callable(self.goal_filter)
        config["custom_goal_map"] = self.goal_map is not None
        return {
            "config": config,
            "rng_state": self._rng.bit_generator.state,
            "curriculum": self.goal_env.get_curriculum_state(),
            "cutoff": self.cutoff.get_state(),
            "alpha": self.alpha,
            "fits": {
                "fitted_at": self.curriculum.fitted_at,
                "omega_fitted_at": self.curriculum.omega_fitted_at,
                "n_refits": self.n_refits,
                "n_omega_fits": self.n_omega_fits,
            },
            "desired_goals": self.desired_goals.get_state(),
            "env": env_signature(self.goal_env),
        }

    def _restore(self, state: dict[str, Any]) -> None:
        curriculum = self.curriculum
        assert self.cutoff is not None and curriculum is not None and self.goal_env is not None
        assert self.desired_goals is not None
        self._check_env(state["env"], self._state_source())
        self._rng.bit_generator.state = state["rng_state"]
        self.goal_env.set_curriculum_state(state["curriculum"])
        self.cutoff.set_state(state["cutoff"])
        curriculum.alpha = float(state["alpha"])
        fits = state["fits"]
        curriculum.omega_fitted_at = int(fits["omega_fitted_at"])
        curriculum.n_refits, curriculum.n_omega_fits = int(fits["n_refits"]), int(fits["n_omega_fits"])
        # The density itself is not saved: refitted from the restored buffer before the next choice.
        curriculum.fitted_at = -1
        self.desired_goals.set_state(state["desired_goals"])

    @classmethod
    def _read_state(cls, path: str) -> dict[str, Any]:
        return read_state(
            path, entry=MEGA_STATE_ENTRY, keys=MEGA_STATE_KEYS, config_keys=("omega",), name="MEGA", writer="MEGACallback"
        )

    @classmethod
    def _check_config(cls, config: dict[str, Any]) -> None:
        if config.pop("custom_goal_filter", False) and config.get("goal_filter") is None:
            raise ValueError("The saved run had a goal_filter (a callable): pass goal_filter=... to MEGACallback.load.")
        if config.pop("custom_goal_map", False) and config.get("goal_map") is None:
            raise ValueError("The saved run had a goal_map (a callable): pass goal_map=... to MEGACallback.load.")
        config.setdefault("goal_map", None)  # runs saved before goal_map existed

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: BaseAlgorithm | None = None, **kwargs: Any) -> MEGACallback:
        """Rebuild the callback saved by :meth:`save`; with ``model``, attach it now so that the restored
        curriculum already chooses the goals of the first episode of the next ``learn``.

        :param path: the model's file
        :param model: the loaded model (``Model.load(path, env=VecGoalCurriculum(...))``) with its replay buffer
        :param kwargs: settings to override (``goal_filter`` and ``goal_map`` are required if the saved run had them)
        :return: the callback, to pass to ``model.learn(..., reset_num_timesteps=False)``
        """
        callback: MEGACallback = super().load(path, model, **kwargs)
        return callback
