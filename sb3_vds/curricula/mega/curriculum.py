"""The MEGA and OMEGA curricula (Pitis, Chan, Zhao, Stadie, Ba, ICML 2020): candidates are achieved goals from the
replay buffer; MEGA selects the one of lowest achieved-goal density among those the critic deems within reach,
OMEGA (Section 5) keeps the env's own goal with probability alpha.

:class:`~sb3_vds.MEGACallback` builds it; its warm-up is the curriculum's own: until the buffer holds a completed
episode, each episode keeps the goal its env drew (the authors' choice too).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sb3_vds.curricula.base import Curriculum, GoalChoice, ObsDict, Selection, tile_candidates
from sb3_vds.curricula.mega.achievability import CutoffSchedule
from sb3_vds.curricula.mega.density import GaussianKDE, omega_alpha
from sb3_vds.curricula.mega.replay_goals import DesiredGoalRecord, ReplayGoalProposer

#: OMEGA's sample of desired goals for p_dg.
OMEGA_SAMPLES = 1_000


class MEGACurriculum(Curriculum):
    """MEGA (Section 4), or OMEGA (Section 5) with ``omega=True``.

    :param proposer: achieved goals of completed episodes from the replay buffer (the candidates)
    :param density: the achieved goals' density estimate, refitted from the buffer on the schedule below
    :param values: ``values(observations) -> (B,)``, Q(s, g, pi(s, g)) of each row (the model's critic)
    :param cutoff: the achievability cutoff's schedule (-1/0 units)
    :param value_offset: subtracted from ``values`` to read them in -1/0 units
    :param value_scale: what ``values - value_offset`` is divided by to read them in -1/0 units (dense rewards: minus
        the per-step reward of missing the goal; sparse rewards: 1)
    :param gradient_steps: the model's gradient steps so far (the refit schedule counts them)
    :param fit_rng: the generator of the density's samples (the callback's)
    :param n_candidates: achieved goals per episode start (MEGA: 100); OMEGA adds the env's own goal
    :param omega: OMEGA: keep the env's own goal with probability alpha (0 until its first fit)
    :param desired_goals: OMEGA's record of the env's own goals (its p_dg sample)
    :param density_samples: achieved goals the density is fitted on
    :param refit_every: gradient steps between density refits (refitted right before the first choice due)
    :param omega_refit_every: gradient steps between OMEGA's fits of alpha
    """

    name = "mega"
    deferred = True

    def __init__(
        self,
        proposer: ReplayGoalProposer,
        density: GaussianKDE,
        values: Callable[[ObsDict], np.ndarray],
        cutoff: CutoffSchedule,
        value_offset: float,
        gradient_steps: Callable[[], int],
        fit_rng: np.random.Generator,
        n_candidates: int = 100,
        omega: bool = False,
        desired_goals: DesiredGoalRecord | None = None,
        density_samples: int = 10_000,
        refit_every: int = 1,
        omega_refit_every: int = 100,
        value_scale: float = 1.0,
    ) -> None:
        super().__init__(n_candidates)
        if not value_scale > 0:
            raise ValueError(f"MEGACurriculum: value_scale must be > 0, got {value_scale}.")
        self.value_scale = float(value_scale)
        if omega and desired_goals is None:
            raise ValueError("MEGACurriculum(omega=True) needs desired_goals, OMEGA's record of the env's own goals.")
        self.name = "omega" if omega else "mega"
        self.proposer = proposer
        self.density = density
        self.values = values
        self.cutoff = cutoff
        self.value_offset = float(value_offset)
        self.omega = omega
        self.desired_goals = desired_goals
        self.alpha = 0.0
        self._gradient_steps = gradient_steps
        self._fit_rng = fit_rng
        self.density_samples = density_samples
        self.refit_every = refit_every
        self.omega_refit_every = omega_refit_every
        #: Density refits and OMEGA fits so far, the gradient step of the last ones, and their seconds.
        self.n_refits = 0
        self.n_omega_fits = 0
        self.fitted_at = -1
        self.omega_fitted_at = 0
        self.fit_seconds = 0.0
        self._warming_up = False

    # Where the candidates come from ------------------------------------------------------------------

    def propose(self, choice: GoalChoice, rng: np.random.Generator) -> np.ndarray:
        """Achieved goals (OMEGA: and the env's own goal, last); the env's own goal alone while the buffer holds no
        completed episode.

        :param choice: the starting envs
        :param rng: the curriculum's generator
        :return: ``(n, N, goal_dim)`` (OMEGA: ``N + 1``)
        """
        own = np.asarray(choice.env_goals, dtype=np.float64).reshape(choice.n_envs, 1, -1)
        self._warming_up = not self.proposer.has_data()
        if self._warming_up:
            return own
        self.refit_if_due()
        achieved = self.proposer(choice.env_indices, self.n_candidates, rng)
        return np.concatenate([achieved, own.astype(achieved.dtype)], axis=1) if self.omega else achieved

    def refit_if_due(self) -> None:
        """Refit the density (and OMEGA's alpha) if their schedule says so."""
        updates = int(self._gradient_steps())
        start = time.perf_counter()
        if not self.density.fitted or updates - self.fitted_at >= self.refit_every:
            self.density.fit(self.proposer.sample(self.density_samples, self._fit_rng))
            self.fitted_at = updates
            self.n_refits += 1
        if self.omega and self.desired_goals and updates - self.omega_fitted_at >= self.omega_refit_every:
            self.alpha = omega_alpha(self.density, self.desired_goals.sample(OMEGA_SAMPLES, self._fit_rng))
            self.omega_fitted_at = updates
            self.n_omega_fits += 1
        self.fit_seconds += time.perf_counter() - start

    # How one is selected -----------------------------------------------------------------------------

    def q_values(self, observations: ObsDict, candidates: np.ndarray) -> np.ndarray:
        """Q(s0, g, pi(s0, g)) of every candidate in the env's own convention, one batched pass.

        :param observations: the first observation of each starting env, each key ``(n, ...)``
        :param candidates: ``(n, N, goal_dim)``
        :return: ``(n, N)``
        """
        n_envs, n_candidates = candidates.shape[:2]
        # As the policy would see the episode start with each candidate as its goal.
        return np.asarray(self.values(tile_candidates(observations, candidates)), dtype=np.float64).reshape(
            n_envs, n_candidates
        )

    def _minimum_density(self, log_density: np.ndarray, q: np.ndarray, stats: dict[str, float]) -> np.ndarray:
        """argmin density among the candidates whose Q (``q``, in the cutoff's units) reaches the cutoff, per env
        (argmax Q where none does)."""
        eligible = q >= self.cutoff.cutoff
        chosen = np.where(eligible, log_density, np.inf).argmin(axis=1)
        nothing = ~eligible.any(axis=1)
        chosen[nothing] = q[nothing].argmax(axis=1)
        stats["excluded_share"] = float(1.0 - eligible.mean())
        return chosen

    def cutoff_units(self, q: np.ndarray) -> np.ndarray:
        """Values in the cutoff's units: the returns of -1/0 rewards (a per-step reward of -1 while the goal is
        missed), whatever the env's own reward scale.

        :param q: values in the env's convention (:meth:`q_values`)
        :return: ``(q - value_offset) / value_scale``
        """
        return (q - self.value_offset) / self.value_scale

    def select(self, choice: GoalChoice, candidates: np.ndarray, rng: np.random.Generator) -> Selection:
        """MEGA's deterministic choice; OMEGA draws one uniform number per env from ``rng``, whatever alpha, and keeps
        the env's own goal (the last candidate) where it is below alpha and the goal's Q reaches the cutoff.

        :param choice: the starting envs
        :param candidates: what :meth:`propose` returned
        :param rng: the curriculum's generator
        :return: the chosen indices and the choice's statistics
        """
        n_envs, n_columns = candidates.shape[:2]
        if self._warming_up:
            return Selection(np.zeros(n_envs, dtype=np.int64), {})
        stats: dict[str, float] = {}
        q = self.q_values(choice.observations, candidates)
        units = self.cutoff_units(q)
        # The cutoff's floor follows the lowest value seen among the candidates.
        self.cutoff.observe(units)
        log_density = self.density.log_density(candidates.reshape(n_envs, n_columns, -1))
        if self.omega:
            uniforms = rng.random(n_envs)
            chosen = self._minimum_density(log_density[:, :-1], units[:, :-1], stats)
            reachable = units[:, -1] >= self.cutoff.cutoff
            keep = (uniforms < self.alpha) & reachable
            chosen = np.where(keep, n_columns - 1, chosen)
        else:
            chosen = self._minimum_density(log_density, units, stats)
        rows = np.arange(n_envs)
        stats["chosen_log_density"] = float(np.mean(log_density[rows, chosen]))
        stats["chosen_q"] = float(np.mean(q[rows, chosen]))
        stats["cutoff"] = self.cutoff.cutoff * self.value_scale + self.value_offset
        stats["alpha"] = self.alpha
        if self.omega:
            stats["own_goal_share"] = float(keep.mean())
        return Selection(chosen, stats)
