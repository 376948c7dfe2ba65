"""``VDSCallback``: builds the VDS curriculum around a value ensemble, and trains the ensemble on the replay buffer."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from numbers import Integral
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_vds.common._validation import check_bool, check_choice, check_float, check_int
from sb3_vds.common.buffers import draw_ensemble_batches
from sb3_vds.common.rewards import check_return_range, env_return_range
from sb3_vds.common.rollouts import cover_first_episodes
from sb3_vds.common.sb3_internals import vec_normalize_env
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.state import ARCHITECTURE_KEYS, STATE_ENTRY, env_signature, read_state, short_error
from sb3_vds.curricula.vds.curriculum import VDSCurriculum, resolve_disagreement
from sb3_vds.curricula.vds.ensemble import (
    ACTOR_PRECISIONS,
    MEMBER_INITS,
    MEMBER_PRECISIONS,
    NORMALIZERS,
    TARGET_UPDATES,
    QEnsemble,
    actor_dtype,
)
from sb3_vds.curricula.vds.worker import can_fork
from sb3_vds.curricula.wrapper import VecGoalCurriculum

#: How saved VDS states without these settings trained (sb3_vds before 0.6): targets moved after every update,
#: PyTorch's initialisation, the policy's normaliser, members in float32.
LEGACY_SETTINGS = {"target_update": "update", "init": "torch", "normalizer": "policy", "member_precision": "float32"}


class VDSCallback(CurriculumCallback):
    """Value Disagreement Sampling: train a K-member Q-ensemble and choose training goals where it disagrees.

    Add it to ``model.learn`` on a model whose env is a :class:`~sb3_vds.VecGoalCurriculum`::

        env = VecGoalCurriculum(make_vec_env("MazeB-v0", n_envs=2))
        model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer)
        model.learn(100_000, callback=VDSCallback(ensemble_size=3, n_candidates=1000, disagreement="std"))

    The ensemble trains on the model's replay buffer right before each of the model's training phases (a training
    cycle: SB3's rollout), with ``updates_per_step`` ensemble updates per policy gradient step; after the cycle's
    updates its targets move once by Polyak 0.95, as in the authors' code. Its members start as the authors'
    (``init="xavier"``) and normalise their inputs with their own statistics of the real transitions
    (``normalizer="own"``). The sizes are smaller than the authors' (``sb3_vds.her.presets.ENSEMBLE_PRESETS``:
    ``"authors-maze"``, ``"authors-fetch"``), chosen on MazeB; ``benchmarks/RESULTS.md`` has the grids and the cost.

    :param ensemble_size: K, number of Q-functions (at least 2 unless ``disagreement="uniform"``)
    :param n_candidates: N, candidate goals per episode start (None: the ``n_candidates`` the
        ``VecGoalCurriculum`` was built with, 1000 by default)
    :param disagreement: f, one of ``"std"``, ``"var"``, ``"tanh"``, ``"exp"``, ``"uniform"``, or a callable
        on the std tensor
    :param hidden_sizes: hidden layers of every member
    :param batch_size: transitions per member and update
    :param updates_per_step: ensemble updates per policy gradient step (fractions accumulate)
    :param learning_rate: Adam learning rate of the ensemble
    :param tau: Polyak coefficient of the ensemble's targets (SB3 convention: 0.05 once per cycle is the authors'
        Polyak 0.95)
    :param target_update: ``"cycle"``: ``tau`` applied once per training cycle, after its updates (the authors');
        ``"update"``: after every ensemble update (SB3's schedule for its own networks), as many times faster as a
        cycle has ensemble updates: 20 at the defaults, 40 and 100 with the authors' maze and Fetch presets. A
        cycle is one of SB3's rollouts (``train_freq``): one episode per env and 40 policy updates in sb3_vds's
        configurations, as the authors'; with SB3's ``train_freq=1`` it is a single step, and the targets then move
        after each step's updates, about as fast as ``"update"``
    :param init: the members' initial weights: ``"xavier"`` (the authors': Glorot-uniform, zero biases) or
        ``"torch"`` (PyTorch's ``nn.Linear`` default)
    :param normalizer: ``"own"``: the members' observation inputs normalised by the ensemble's own running
        statistics of the real transitions (the authors'); ``"policy"``: the actor's features (its normaliser)
    :param relabel: train the ensemble on HER-relabelled transitions too (the original: real ones only)
    :param clip_return: clip targets and scores to the discounted return's range under the env's sparse rewards:
        ``[-1/(1-gamma), 0]`` for -1/0 rewards, ``[0, 1/(1-gamma)]`` for 0/1 rewards (PointMaze/AntMaze); other
        rewards are refused (pass ``clip_return=False``), see :func:`sb3_vds.common.rewards.reward_convention`
    :param actor_precision: precision of the actor's passes for the ensemble (its targets' next actions, the
        candidates' actions): ``"auto"`` is bfloat16 on CPUs with bfloat16 instructions (AMX, AVX512-BF16), else
        float32 (:func:`sb3_vds.curricula.vds.ensemble.actor_dtype`);
        a resumed run keeps the precision it trained with unless this names one
    :param member_precision: precision of the members' hidden layers in training: ``"float32"`` (the authors') or
        ``"bfloat16"`` (autocast, the output layer, weights, Adam and the scoring of candidates in float32; faster for
        members as wide as the authors' on CPUs with bfloat16 instructions, see
        :func:`sb3_vds.curricula.vds.ensemble.member_dtype`; the Performance page has the figures)
    :param background_updates: run the ensemble's updates in a worker process beside the policy's training
        (:meth:`QEnsemble.train_in_background`, Linux: the same numbers as running them first); None: where torch
        runs on one thread and the machine has a core more (:meth:`QEnsemble.spare_core`) and a rollout ends
        with at least :attr:`BACKGROUND_MIN_UPDATES` updates
    :param verbose: verbosity

    The callback follows the model's env: after ``model.set_env(VecGoalCurriculum(...))``, the next ``learn``
    with this callback hands its curriculum (and ``n_candidates``) to the new env and warns; the ensemble
    trains on. ``learn`` resets the new env before callbacks start, so call ``vds_callback.init_callback(model)``
    right after ``set_env`` to have VDS select those first goals too.
    """

    STATE_ENTRY = STATE_ENTRY
    STATE_NAME = "VDS"
    HANDLE = "vds_callback"
    CARRIED_STATE = "the ensemble and the generators"
    LOG_PREFIX = "vds"
    #: Fewest ensemble updates at a rollout's end that ``background_updates=None`` hands to the worker.
    BACKGROUND_MIN_UPDATES = 4

    def __init__(
        self,
        ensemble_size: int = 3,
        n_candidates: int | None = None,
        disagreement: str | Callable[[th.Tensor], th.Tensor] = "std",
        hidden_sizes: Sequence[int] = (64, 64),
        batch_size: int = 256,
        updates_per_step: float = 0.5,
        learning_rate: float = 1e-3,
        tau: float = 0.05,
        target_update: str = "cycle",
        init: str = "xavier",
        normalizer: str = "own",
        relabel: bool = False,
        clip_return: bool = True,
        actor_precision: str = "auto",
        member_precision: str = "float32",
        background_updates: bool | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        resolve_disagreement(disagreement)
        ensemble_size = check_int("VDSCallback", "ensemble_size", ensemble_size, 1, 3)
        if ensemble_size < 2 and disagreement != "uniform":
            raise ValueError(
                f"ensemble_size={ensemble_size}: a disagreement needs at least 2 members (the paper uses 3); "
                "use disagreement='uniform' for plain HER."
            )
        if n_candidates is not None:
            n_candidates = check_int("VDSCallback", "n_candidates", n_candidates, 1, 1000)
        if isinstance(hidden_sizes, (str, bytes)) or not isinstance(hidden_sizes, Sequence) or not hidden_sizes:
            raise TypeError(
                f"VDSCallback: hidden_sizes must be a non-empty sequence of layer sizes, got {hidden_sizes!r}: "
                "pass e.g. hidden_sizes=(64, 64)."
            )
        if not all(isinstance(size, Integral) and not isinstance(size, bool) and size >= 1 for size in hidden_sizes):
            raise ValueError(
                f"VDSCallback: hidden_sizes must be positive integer layer sizes, got {tuple(hidden_sizes)!r}: "
                "pass e.g. hidden_sizes=(64, 64)."
            )
        self.hidden_sizes = tuple(int(size) for size in hidden_sizes)
        self.ensemble_size = ensemble_size
        self.n_candidates = n_candidates
        self.disagreement = disagreement
        self.batch_size = check_int("VDSCallback", "batch_size", batch_size, 1, 256)
        self.updates_per_step = check_float(
            "VDSCallback", "updates_per_step", updates_per_step, 0.5, low=0.0, note="ensemble updates per policy step"
        )
        self.learning_rate = check_float("VDSCallback", "learning_rate", learning_rate, 1e-3, low=0.0, low_open=True)
        self.tau = check_float(
            "VDSCallback", "tau", tau, 0.05, low=0.0, high=1.0, low_open=True, note="Polyak coefficient, SB3 convention"
        )
        self.target_update = check_choice("VDSCallback", "target_update", target_update, TARGET_UPDATES)
        self.init = check_choice("VDSCallback", "init", init, MEMBER_INITS)
        self.normalizer = check_choice("VDSCallback", "normalizer", normalizer, NORMALIZERS)
        self.relabel = check_bool("VDSCallback", "relabel", relabel)
        self.clip_return = check_bool("VDSCallback", "clip_return", clip_return)
        self.actor_precision = check_choice("VDSCallback", "actor_precision", actor_precision, ACTOR_PRECISIONS)
        self.member_precision = check_choice("VDSCallback", "member_precision", member_precision, MEMBER_PRECISIONS)
        self.background_updates = (
            None if background_updates is None else check_bool("VDSCallback", "background_updates", background_updates)
        )
        if self.background_updates and not can_fork():
            raise ValueError(
                f"VDSCallback: background_updates=True trains the ensemble in a forked worker process, which needs "
                f"Linux (this is {sys.platform}): pass None (the updates then run in the training loop) or False."
            )
        self.ensemble: QEnsemble | None = None
        self.n_ensemble_updates = 0
        self._update_budget = 0.0
        self._losses: list[float] = []
        #: Vec-env steps of the replay buffer already added to the ensemble's own normaliser.
        self._normalized_steps = 0

    # Set-up ------------------------------------------------------------------------------------------

    def _setup(self, model: OffPolicyAlgorithm) -> VDSCurriculum:
        goal_env = self.goal_env
        assert goal_env is not None
        # The policy's own target clip must fit the env's rewards too (e.g. not (-T, 0) on 0/1 rewards).
        check_return_range(getattr(model.policy, "return_range", None), goal_env, model.gamma)
        cover_first_episodes(model)
        self._check_normalization()
        self.ensemble = QEnsemble(
            model.policy,
            gamma=model.gamma,
            ensemble_size=self.ensemble_size,
            hidden_sizes=self.hidden_sizes,
            learning_rate=self.learning_rate,
            tau=self.tau,
            target_update=self.target_update,
            init=self.init,
            normalizer=self.normalizer,
            clip_return=self.clip_return,
            return_range=env_return_range(goal_env, model.gamma) if self.clip_return else None,
            actor_precision=self.actor_precision,
            member_precision=self.member_precision,
        )
        # Seeded from the model's seed, apart from SB3's own streams: same seed, same run.
        self._rng = np.random.default_rng(None if model.seed is None else [model.seed, 0x454E53])
        n_candidates = goal_env.default_n_candidates if self.n_candidates is None else self.n_candidates
        return VDSCurriculum(self.ensemble, n_candidates, self.disagreement)

    def _reattach_summary(self, goal_env: VecGoalCurriculum) -> str:
        return (
            "the VDS curriculum now chooses the new VecGoalCurriculum's goals "
            f"(n_candidates={goal_env.n_candidates}), the ensemble trains on"
        )

    # Training ----------------------------------------------------------------------------------------

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, OffPolicyAlgorithm) and self.ensemble is not None and self.goal_env is not None
        self._normalize_new_transitions(model)
        # Same condition and count as OffPolicyAlgorithm.learn uses for the policy's training right after.
        if model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
            if model.gradient_steps >= 0:
                gradient_steps = model.gradient_steps
            else:
                gradient_steps = int(self.locals.get("num_collected_steps", 1)) * model.n_envs
            self._update_budget += gradient_steps * self.updates_per_step
            n_updates = int(self._update_budget)
            self._update_budget -= n_updates
            if n_updates > 0:
                self._train_ensemble(model, n_updates)
        self._log()

    def _normalize_new_transitions(self, model: OffPolicyAlgorithm) -> None:
        """Add the observations stored since the last cycle to the ensemble's own normaliser (the authors' value
        ensemble updated its statistics with every new episode's real transitions, before the cycle's updates)."""
        assert self.ensemble is not None
        buffer = model.replay_buffer
        steps = model.num_timesteps // model.n_envs
        if self.ensemble.obs_normalizer is None or buffer is None or not isinstance(buffer.observations, dict):
            self._normalized_steps = steps
            return
        new = min(steps - self._normalized_steps, buffer.buffer_size)
        self._normalized_steps = steps
        if new <= 0:
            return
        rows = (buffer.pos - new + np.arange(new)) % buffer.buffer_size
        self.ensemble.update_normalizer(
            {key: value[rows].reshape(new * buffer.n_envs, *value.shape[2:]) for key, value in buffer.observations.items()}
        )

    def _train_ensemble(self, model: OffPolicyAlgorithm, n_updates: int) -> None:
        assert self.ensemble is not None
        start = time.perf_counter()
        # Every draw now, in order (the batches are gathered when they are trained, before the buffer changes:
        # _on_rollout_start waits for background updates).
        gather = draw_ensemble_batches(
            model.replay_buffer,  # type: ignore[arg-type]
            n_updates,
            self.ensemble_size,
            self.batch_size,
            self._rng,
            relabel=self.relabel,
            env=vec_normalize_env(model),
        )
        self.update_seconds += time.perf_counter() - start
        self.n_ensemble_updates += n_updates
        if self._in_background(n_updates):
            # Beside the policy's training that follows (on the frozen actor of now: the same numbers).
            self.ensemble.train_in_background(gather, n_updates)
        else:
            losses, seconds = self.ensemble.train_steps(gather(), n_updates)
            self._check_losses(losses)
            self.update_seconds += seconds

    def _in_background(self, n_updates: int) -> bool:
        if self.background_updates is not None:
            return self.background_updates
        # A single update is not worth the hand-over (SAC's one every second step cost more in a worker than in the
        # loop; the Performance page has the figures); DDPG's 20 a rollout are.
        return n_updates >= self.BACKGROUND_MIN_UPDATES and self.ensemble is not None and self.ensemble.spare_core()

    def _collect_updates(self) -> None:
        """Wait for the background updates; count their seconds and losses."""
        if self.ensemble is not None:
            losses, seconds = self.ensemble.collect()
            self._check_losses(losses)
            self.update_seconds += seconds

    def _check_losses(self, losses: list[float]) -> None:
        """Raise on a non-finite loss; ``losses`` are those of the latest updates counted in n_ensemble_updates."""
        for index, loss in enumerate(losses):
            if not math.isfinite(loss):
                raise RuntimeError(
                    f"VDSCallback: the ensemble diverged (TD loss {loss} at update "
                    f"{self.n_ensemble_updates - len(losses) + index + 1}), its goals would fall back to uniform: lower "
                    f"learning_rate (now {self.learning_rate:g}) or tau (now {self.tau:g}), or check the env's "
                    "observations and rewards for NaN."
                )
        self._losses.extend(losses)

    def _on_rollout_start(self) -> None:
        # The rollout's first step adds to the replay buffer that the background updates read.
        self._collect_updates()
        super()._on_rollout_start()

    def _on_training_end(self) -> None:
        self._collect_updates()
        if self.ensemble is not None:
            self.ensemble.close()  # the worker process, if any, ends with learn()

    def _log(self) -> None:
        if self._losses:
            self.logger.record("vds/ensemble_loss", float(np.mean(self._losses)))
            self._losses = []
        self.logger.record("vds/ensemble_updates", self.n_ensemble_updates, exclude="tensorboard")
        self._log_goal_stats()

    # Save / load -------------------------------------------------------------------------------------

    def _config(self) -> dict[str, Any]:
        return {
            "ensemble_size": self.ensemble_size,
            "n_candidates": self.n_candidates,
            "disagreement": self.disagreement if isinstance(self.disagreement, str) else None,
            "hidden_sizes": self.hidden_sizes,
            "batch_size": self.batch_size,
            "updates_per_step": self.updates_per_step,
            "learning_rate": self.learning_rate,
            "tau": self.tau,
            "target_update": self.target_update,
            "init": self.init,
            "normalizer": self.normalizer,
            "relabel": self.relabel,
            "clip_return": self.clip_return,
            "actor_precision": self.actor_precision,
            "member_precision": self.member_precision,
        }

    def get_state(self) -> dict[str, Any]:
        """Everything a resumed run needs: the configuration, the ensemble (weights, targets, optimiser) and
        the generators of the callback and of the curriculum."""
        if self.ensemble is None or self.goal_env is None:
            raise RuntimeError("VDSCallback has no state before training started (call model.learn first).")
        self._collect_updates()
        return {
            "config": self._config(),
            "ensemble": self.ensemble.state_dict(),
            "optimizer": self.ensemble.optimizer.state_dict(),
            "rng_state": self._rng.bit_generator.state,
            "curriculum": self.goal_env.get_curriculum_state(),
            "n_ensemble_updates": self.n_ensemble_updates,
            "update_budget": self._update_budget,
            "normalized_steps": self._normalized_steps,
            "actor_dtype": str(self.ensemble.actor_dtype).removeprefix("torch."),
            "env": env_signature(self.goal_env),
            # What the own normaliser's statistics are of: SB3's preprocessed observations (one-hot, scaled images).
            "normalizer_inputs": "preprocessed",
        }

    def _restore(self, state: dict[str, Any]) -> None:
        assert self.ensemble is not None and self.goal_env is not None
        source = self._state_source()
        if "env" in state:
            self._check_env(state["env"], source)
        raw = self.ensemble.preprocessed_keys()
        if raw and state.get("normalizer_inputs") != "preprocessed":
            raise ValueError(
                f"{source} was saved by an sb3_vds whose ensemble normaliser took the raw values of {raw} (a "
                "Discrete index, unscaled pixels): its statistics do not fit the preprocessed inputs it takes now. "
                "Train a new VDSCallback, or resume with the sb3_vds version that saved it."
            )
        try:
            self.ensemble.load_state_dict(state["ensemble"])
            self.ensemble.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError, KeyError) as error:
            detail = short_error(error, last_line=True)
            raise ValueError(
                f"{source} does not fit this model's ensemble ({detail}): load it into a model of the env and policy "
                "it was saved with, without overriding ensemble_size or hidden_sizes."
            ) from error
        self._rng.bit_generator.state = state["rng_state"]
        self.goal_env.set_curriculum_state(state["curriculum"])
        if self.actor_precision == "auto":  # the run's own precision (float32 in states without one)
            self.ensemble.actor_dtype = actor_dtype(state.get("actor_dtype", "float32"), self.ensemble.device)
        self.n_ensemble_updates = int(state["n_ensemble_updates"])
        self._update_budget = float(state["update_budget"])
        self._normalized_steps = int(state.get("normalized_steps", 0))

    @classmethod
    def _read_state(cls, path: str) -> dict[str, Any]:
        state = read_state(path)
        # A state saved before these settings existed trained as they say: the run resumes as it trained.
        for key, value in LEGACY_SETTINGS.items():
            state["config"].setdefault(key, value)
        if state["config"]["n_candidates"] is None:
            # Saved by a callback given no N: the curriculum's N when it was saved.
            state["config"]["n_candidates"] = int(state["curriculum"]["n_candidates"])
        return state

    @classmethod
    def _check_overrides(cls, state: dict[str, Any], kwargs: dict[str, Any], path: str) -> None:
        for key in ARCHITECTURE_KEYS:
            saved = state["config"][key]
            if key in kwargs and tuple(np.atleast_1d(kwargs[key]).tolist()) != tuple(np.atleast_1d(saved).tolist()):
                raise ValueError(
                    f"VDSCallback.load: {key}={kwargs[key]!r} differs from the saved ensemble's {saved!r} in {path}: "
                    f"the saved weights need the same {key}; drop the override, or train a new VDSCallback."
                )

    @classmethod
    def _check_config(cls, config: dict[str, Any]) -> None:
        if config["disagreement"] is None:
            raise ValueError("The saved disagreement function was a callable: pass disagreement=... to VDSCallback.load.")

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: BaseAlgorithm | None = None, **kwargs: Any) -> VDSCallback:
        """Rebuild the callback saved by :meth:`save`; with ``model``, attach it now so that the restored
        selector already chooses the goals of the first episode of the next ``learn``.

        :param path: the model's file
        :param model: the loaded model (``Model.load(path, env=VecGoalCurriculum(...))``)
        :param kwargs: settings to override (``disagreement`` is required if it was a callable)
        :return: the callback, to pass to ``model.learn(..., reset_num_timesteps=False)``
        """
        callback: VDSCallback = super().load(path, model, **kwargs)
        return callback
