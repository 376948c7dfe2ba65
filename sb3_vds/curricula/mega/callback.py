"""``MEGACallback``: MEGA and OMEGA goal curricula (Pitis et al. 2020) on a ``VecGoalCurriculum``.

The callback owns what the selectors of :mod:`sb3_vds.curricula.mega.selectors` need: the achieved-goal density (refitted from
the replay buffer on a schedule), the cutoff schedule (fed with whether each episode's behavioural goal was
reached), the replay-buffer proposer (:mod:`sb3_vds.curricula.mega.replay_goals`) and, for OMEGA, the record of the env's
own desired goals and alpha. Like :class:`~sb3_vds.VDSCallback` it chooses the goals of episodes begun at an
auto-reset right before their first action, follows ``model.set_env`` and saves its state with the model.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_vds.common._validation import check_bool, check_float, check_int
from sb3_vds.common.rewards import check_target_clip, info_success, reward_convention
from sb3_vds.common.rollouts import cover_first_episodes
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.mega.density import GaussianKDE
from sb3_vds.curricula.mega.replay_goals import (
    DesiredGoalRecord,
    GoalFilter,
    ReplayGoalProposer,
    check_goal_settable,
    maze_is_free,
)
from sb3_vds.curricula.mega.selectors import (
    CriticValue,
    CutoffSchedule,
    MinimumDensitySelector,
    OmegaSelector,
    omega_alpha,
    value_offset,
)
from sb3_vds.curricula.selectors import UniformGoalSelector
from sb3_vds.curricula.state import env_signature, read_state
from sb3_vds.curricula.wrapper import VecGoalCurriculum

#: The entry of MEGA's state in the model's zip, and the keys it holds.
MEGA_STATE_ENTRY = "mega_curriculum.pt"
MEGA_STATE_KEYS = ("config", "rng_state", "curriculum", "cutoff", "alpha", "fits", "desired_goals", "env")
#: OMEGA's sample of desired goals for p_dg, and how many of the env's own goals are kept to draw it from.
OMEGA_SAMPLES = 1_000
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
    episode, goals come from the env's own goal distribution (the authors keep the env's goal itself: the same
    distribution). Behavioural goals are achieved goals: see :mod:`sb3_vds.curricula.mega.replay_goals` for where they are
    valid goals of the env, and ``goal_filter`` for where they are not.

    :param omega: OMEGA: keep the env's own desired goal with probability alpha (0 until the first fit)
    :param n_candidates: achieved goals drawn per episode start (MEGA: 100); OMEGA adds the env's own goal
    :param bandwidth: the kernel's bandwidth in z-scored goal units (MEGA: 0.1)
    :param density_samples: achieved goals the density is fitted on (MEGA: 10,000, with replacement)
    :param refit_every: gradient steps between refits of the density: it is refitted right before the first
        goal choice at least this many gradient steps after the last fit. The authors refit at every
        optimisation call, one gradient step of theirs; 1 (default) refits before every choice that follows
        training, which is as fresh for the goals and cost 0.2% of a 10,000-step MazeB run's wall-clock (DDPG+HER
        defaults, 2 envs; goal choice and refits together: 1.3%)
    :param omega_refit_every: gradient steps between OMEGA's fits of p_dg and alpha (OMEGA: every 100
        optimisation calls; on that MazeB run its fits cost 1.7% of the wall-clock, goal choice and fits 2.8%)
    :param goal_filter: ``goal_filter(goals (k, goal_dim)) -> bools (k,)``, True for achieved goals the env may
        take as its goal (e.g. Fetch's table extent); None: the goal space's finite bounds only
    :param max_episode_steps: T of the cutoff's floor; None: the env's time limit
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
        goal_filter: GoalFilter | None = None,
        max_episode_steps: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.omega = check_bool("MEGACallback", "omega", omega)
        self.n_candidates = check_int("MEGACallback", "n_candidates", n_candidates, 1, 100)
        if self.n_candidates + self.omega > 1000:
            raise ValueError(f"MEGACallback: n_candidates must be at most {1000 - self.omega}: pass e.g. n_candidates=100.")
        self.bandwidth = check_float("MEGACallback", "bandwidth", bandwidth, 0.1, low=0.0, low_open=True)
        self.density_samples = check_int("MEGACallback", "density_samples", density_samples, 1, 10_000)
        self.refit_every = check_int("MEGACallback", "refit_every", refit_every, 1, 1)
        self.omega_refit_every = check_int("MEGACallback", "omega_refit_every", omega_refit_every, 1, 100)
        if goal_filter is not None and not callable(goal_filter):
            raise TypeError(
                f"MEGACallback: goal_filter must be a callable goal_filter(goals) -> bools, got {type(goal_filter).__name__}."
            )
        self.goal_filter = goal_filter
        if max_episode_steps is not None:
            max_episode_steps = check_int("MEGACallback", "max_episode_steps", max_episode_steps, 1, 50)
        self.max_episode_steps = max_episode_steps
        self.density = GaussianKDE(self.bandwidth)
        self.cutoff: CutoffSchedule | None = None
        self.alpha = 0.0
        self.proposer: ReplayGoalProposer | None = None
        self.selector: MinimumDensitySelector | None = None
        self.desired_goals: DesiredGoalRecord | None = None
        #: Density refits and OMEGA fits so far, and the gradient step (``model._n_updates``) of the last ones.
        self.n_refits = 0
        self.n_omega_fits = 0
        self._fitted_at = -1
        self._omega_fitted_at = 0
        self._offset = 0.0
        self._reached = np.zeros(0, dtype=bool)
        # The curriculum's reset count at the last training start: whether the next learn() reset the envs.
        self._resets_seen = 0
        # Whether an episode ended since the last choice: refits are due only right before a goal choice.
        self._choice_pending = False

    # Set-up ------------------------------------------------------------------------------------------

    def _setup(self, model: OffPolicyAlgorithm) -> None:
        curriculum = self.curriculum
        assert curriculum is not None
        check_target_clip(getattr(model.policy, "target_q_clip", None), curriculum, model.gamma)
        cover_first_episodes(model)
        self._check_normalization()
        check_goal_settable(curriculum)
        horizon = self.max_episode_steps
        if horizon is None:
            horizon = getattr(curriculum.get_attr("spec", indices=[0])[0], "max_episode_steps", None)
            if horizon is None:
                raise ValueError("MEGACallback: the env has no time limit (spec.max_episode_steps): pass max_episode_steps=T.")
        # The cutoff compares Q with returns of sparse rewards (its schedule's -T .. 0 scale).
        needs = ("MEGACallback's achievability cutoff reads Q as a sparse return", "Use another curriculum (uniform, vds)")
        self._offset = value_offset(reward_convention(curriculum, needs), model.gamma)
        self.cutoff = CutoffSchedule(model.gamma, int(horizon))
        goal_space = curriculum.observation_space.spaces["desired_goal"]  # type: ignore[attr-defined]
        assert isinstance(goal_space, spaces.Box)
        self.proposer = ReplayGoalProposer(
            lambda: model.replay_buffer,  # type: ignore[arg-type,return-value]
            goal_space,
            maze_is_free(curriculum),
            self.goal_filter,
        )
        # The proposer raises on anything but a dict-observation buffer: now, not at the first goal choice.
        self.proposer.has_data()
        values = CriticValue(model.policy)
        if self.omega:
            self.selector = OmegaSelector(self.density, values, self.cutoff, self._offset, self.alpha)
        else:
            self.selector = MinimumDensitySelector(self.density, values, self.cutoff, self._offset)
        self.desired_goals = DesiredGoalRecord(self.proposer.goal_dim, DESIRED_GOAL_RECORD)
        # Seeded from the model's seed, apart from SB3's own streams and the curriculum's: same seed, same run.
        self._rng = np.random.default_rng(None if model.seed is None else [model.seed, 0x4D454741])

    def _install(self, curriculum: VecGoalCurriculum) -> None:
        self._check_normalization()
        curriculum.defer_choice = True
        self._reached = np.zeros(curriculum.num_envs, dtype=bool)
        self._resets_seen = 0
        self._sync(curriculum)

    def _reattach_summary(self, curriculum: VecGoalCurriculum) -> str:
        name = "OMEGA" if self.omega else "MEGA"
        return f"{name} now chooses the new VecGoalCurriculum's goals from the same replay buffer and density"

    def _sync(self, curriculum: VecGoalCurriculum) -> None:
        """Plug MEGA into the curriculum once the buffer holds data (refitting what is due), else the env's goals."""
        assert self.proposer is not None and self.selector is not None
        if not self.proposer.has_data():
            # Nothing to choose from: one draw from the env's own goal distribution, i.e. the env's goal.
            curriculum.proposer = None
            curriculum.selector = UniformGoalSelector()
            curriculum.n_candidates = 1
            return
        self._refit_if_due()
        curriculum.proposer = self._propose
        curriculum.selector = self.selector
        curriculum.n_candidates = self.n_candidates + self.omega

    def _refit_if_due(self) -> None:
        assert self.proposer is not None
        updates = int(self.model._n_updates)
        start = time.perf_counter()
        if not self.density.fitted or updates - self._fitted_at >= self.refit_every:
            self.density.fit(self.proposer.sample(self.density_samples, self._rng))
            self._fitted_at = updates
            self.n_refits += 1
        if self.omega and self.desired_goals and updates - self._omega_fitted_at >= self.omega_refit_every:
            self.alpha = omega_alpha(self.density, self.desired_goals.sample(OMEGA_SAMPLES, self._rng))
            assert isinstance(self.selector, OmegaSelector)
            self.selector.alpha = self.alpha
            self._omega_fitted_at = updates
            self.n_omega_fits += 1
        self.update_seconds += time.perf_counter() - start

    def _propose(self, indices: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        assert self.proposer is not None
        if not self.omega:
            return self.proposer(indices, n, rng)
        achieved = self.proposer(indices, n - 1, rng)
        # OMEGA's last candidate: the env's own goal, as its start observation showed it before the choice.
        assert self.curriculum is not None and self.curriculum.own_goals is not None
        return np.concatenate([achieved, self.curriculum.own_goals[:, None].astype(achieved.dtype)], axis=1)

    # Training ----------------------------------------------------------------------------------------

    def _on_training_start(self) -> None:
        assert self.curriculum is not None and self.desired_goals is not None
        if not self.curriculum.just_reset or self.curriculum.resets == self._resets_seen:
            return  # learn(reset_num_timesteps=False) goes on with the episodes under way (or this reset is recorded)
        # learn() has just reset the envs: every episode starts anew, with the env's own goals to record
        # (OMEGA's p_dg counts every episode start, as the auto-resets' in _on_step).
        self._resets_seen = self.curriculum.resets
        self._reached = np.zeros(self.curriculum.num_envs, dtype=bool)
        if self.omega and self.curriculum.own_goals is not None:
            self.desired_goals.add(self.curriculum.own_goals)

    def _choose_deferred(self, *copies: dict[str, np.ndarray] | None) -> None:
        assert self.curriculum is not None
        if self._choice_pending:
            self._sync(self.curriculum)
            self._choice_pending = False
        self.curriculum.choose_deferred_goals(*copies)

    def _on_step(self) -> bool:
        assert self.cutoff is not None and self.desired_goals is not None
        dones = np.asarray(self.locals["dones"], dtype=bool)
        successes = np.array([info_success(info) > 0 for info in self.locals["infos"]], dtype=bool)
        # An episode's goal counts as reached if it was reached at any of its steps (MEGA's cutoff schedule).
        self._reached |= successes
        if np.any(dones):
            self._choice_pending = True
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
        self.logger.record("mega/cutoff", self.cutoff.cutoff + self._offset)
        self.logger.record("mega/cutoff_floor", self.cutoff.floor + self._offset)
        self.logger.record("mega/alpha", self.alpha)
        self.logger.record("mega/density_refits", self.n_refits, exclude="tensorboard")

    # Save / load -------------------------------------------------------------------------------------

    def _config(self) -> dict[str, Any]:
        return {
            "omega": self.omega,
            "n_candidates": self.n_candidates,
            "bandwidth": self.bandwidth,
            "density_samples": self.density_samples,
            "refit_every": self.refit_every,
            "omega_refit_every": self.omega_refit_every,
            # A callable cannot be saved: MEGACallback.load asks for it again (see _check_config).
            "goal_filter": None,
            "max_episode_steps": self.max_episode_steps,
        }

    def get_state(self) -> dict[str, Any]:
        """Everything a resumed run needs: the configuration, the cutoff schedule, alpha, the fit schedule, the
        recorded desired goals and the generators of the callback and of the curriculum (the density is refitted
        from the restored replay buffer)."""
        if self.cutoff is None or self.curriculum is None or self.desired_goals is None:
            raise RuntimeError("MEGACallback has no state before training started (call model.learn first).")
        config = self._config()
        config["custom_goal_filter"] = self.goal_filter is not None
        return {
            "config": config,
            "rng_state": self._rng.bit_generator.state,
            "curriculum": self.curriculum.get_curriculum_state(),
            "cutoff": self.cutoff.get_state(),
            "alpha": self.alpha,
            "fits": {
                "fitted_at": self._fitted_at,
                "omega_fitted_at": self._omega_fitted_at,
                "n_refits": self.n_refits,
                "n_omega_fits": self.n_omega_fits,
            },
            "desired_goals": self.desired_goals.get_state(),
            "env": env_signature(self.curriculum),
        }

    def _restore(self, state: dict[str, Any]) -> None:
        assert self.cutoff is not None and self.curriculum is not None and self.desired_goals is not None
        self._check_env(state["env"], self._state_source())
        self._rng.bit_generator.state = state["rng_state"]
        self.curriculum.set_curriculum_state(state["curriculum"])
        self.cutoff.set_state(state["cutoff"])
        self.alpha = float(state["alpha"])
        if isinstance(self.selector, OmegaSelector):
            self.selector.alpha = self.alpha
        fits = state["fits"]
        self._omega_fitted_at = int(fits["omega_fitted_at"])
        self.n_refits, self.n_omega_fits = int(fits["n_refits"]), int(fits["n_omega_fits"])
        # The density itself is not saved: refitted from the restored buffer before the next choice.
        self._fitted_at = -1
        self.desired_goals.set_state(state["desired_goals"])
        self._sync(self.curriculum)

    @classmethod
    def _read_state(cls, path: str) -> dict[str, Any]:
        return read_state(
            path, entry=MEGA_STATE_ENTRY, keys=MEGA_STATE_KEYS, config_keys=("omega",), name="MEGA", writer="MEGACallback"
        )

    @classmethod
    def _check_config(cls, config: dict[str, Any]) -> None:
        if config.pop("custom_goal_filter", False) and config.get("goal_filter") is None:
            raise ValueError("The saved run had a goal_filter (a callable): pass goal_filter=... to MEGACallback.load.")

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: BaseAlgorithm | None = None, **kwargs: Any) -> MEGACallback:
        """Rebuild the callback saved by :meth:`save`; with ``model``, attach it now so that the restored
        curriculum already chooses the goals of the first episode of the next ``learn``.

        :param path: the model's file
        :param model: the loaded model (``Model.load(path, env=VecGoalCurriculum(...))``) with its replay buffer
        :param kwargs: settings to override (``goal_filter`` is required if the saved run had one)
        :return: the callback, to pass to ``model.learn(..., reset_num_timesteps=False)``
        """
        callback: MEGACallback = super().load(path, model, **kwargs)
        return callback
