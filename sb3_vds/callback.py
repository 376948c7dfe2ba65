"""``VDSCallback``: owns and trains the value ensemble and plugs its selector into ``VecGoalCurriculum``."""

from __future__ import annotations

import io
import os
import time
import zipfile
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_vds._deprecation import module_getattr
from sb3_vds.buffers import sample_ensemble_batch
from sb3_vds.ensemble import QEnsemble
from sb3_vds.rewards import check_target_clip, env_target_clip
from sb3_vds.selectors import ValueDisagreementSelector, resolve_disagreement
from sb3_vds.wrapper import VecGoalCurriculum, find_curriculum

#: Name of the curriculum's entry in the model's zip (not ``.pth``: SB3's ``load`` matches those exactly).
STATE_ENTRY = "vds_curriculum.pt"


class VDSCallback(BaseCallback):
    """Value Disagreement Sampling: train a K-member Q-ensemble and choose training goals where it disagrees.

    Add it to ``model.learn`` on a model whose env is a :class:`~sb3_vds.VecGoalCurriculum`::

        env = VecGoalCurriculum(make_vec_env("MazeB-v0", n_envs=2))
        model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer)
        model.learn(100_000, callback=VDSCallback(ensemble_size=3, n_candidates=1000, disagreement="std"))

    The ensemble trains on the model's replay buffer right before each of the model's training phases, with
    ``updates_per_step`` ensemble updates per policy gradient step. The defaults are cheaper than the paper's
    settings (:data:`sb3_vds.presets.PAPER_ENSEMBLE_KWARGS`) and were chosen by measurement on MazeB
    (``benchmarks/RESULTS.md``, grid ``ensemble-defaults-mazeb``): small members trained every second policy
    step beat HER (3 seeds) at about 1.12x HER's wall-clock; trained every fourth step, the curriculum did no better than HER;
    ``updates_per_step=1.0`` was not clearly better than every second step (its interval spans zero) and
    cost about 1.24x.

    :param ensemble_size: K, number of Q-functions (at least 2 unless ``disagreement="uniform"``)
    :param n_candidates: N, candidate goals per episode start; replaces the ``VecGoalCurriculum``'s own
        ``n_candidates`` when training starts (None keeps the curriculum's, 1000 by default)
    :param disagreement: f, one of ``"std"``, ``"var"``, ``"tanh"``, ``"exp"``, ``"uniform"``, or a callable
        on the std tensor
    :param hidden_sizes: hidden layers of every member
    :param batch_size: transitions per member and update
    :param updates_per_step: ensemble updates per policy gradient step (fractions accumulate)
    :param learning_rate: Adam learning rate of the ensemble
    :param tau: Polyak coefficient of the ensemble's targets (SB3 convention)
    :param relabel: train the ensemble on HER-relabelled transitions too (the original: real ones only)
    :param clip_return: clip targets and scores to the discounted return's range under the env's sparse rewards:
        ``[-1/(1-gamma), 0]`` for -1/0 rewards, ``[0, 1/(1-gamma)]`` for 0/1 rewards (PointMaze/AntMaze); other
        rewards are refused (pass ``clip_return=False``), see :func:`sb3_vds.rewards.reward_convention`
    :param verbose: verbosity
    """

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
        relabel: bool = False,
        clip_return: bool = True,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        resolve_disagreement(disagreement)
        if ensemble_size < 1 or (ensemble_size < 2 and disagreement != "uniform"):
            raise ValueError(
                f"ensemble_size={ensemble_size}: a disagreement needs at least 2 members (the paper uses 3); "
                "use disagreement='uniform' for plain HER."
            )
        if n_candidates is not None and n_candidates < 1:
            raise ValueError(f"n_candidates must be at least 1, got {n_candidates}.")
        if batch_size < 1 or updates_per_step < 0 or not hidden_sizes or min(hidden_sizes) < 1:
            raise ValueError("batch_size >= 1, updates_per_step >= 0 and non-empty positive hidden_sizes are required.")
        self.ensemble_size = ensemble_size
        self.n_candidates = n_candidates
        self.disagreement = disagreement
        self.hidden_sizes = tuple(int(size) for size in hidden_sizes)
        self.batch_size = batch_size
        self.updates_per_step = updates_per_step
        self.learning_rate = learning_rate
        self.tau = tau
        self.relabel = relabel
        self.clip_return = clip_return
        self.ensemble: QEnsemble | None = None
        self.curriculum: VecGoalCurriculum | None = None
        self.n_ensemble_updates = 0
        self._update_budget = 0.0
        self._losses: list[float] = []
        self._rng = np.random.default_rng()
        self._attached_to: BaseAlgorithm | None = None
        self._pending_state: dict[str, Any] | None = None
        #: Wall-clock seconds spent sampling ensemble batches and updating the ensemble.
        self.update_seconds = 0.0

    # Set-up ------------------------------------------------------------------------------------------

    def _init_callback(self) -> None:
        if self._attached_to is self.model:
            return
        model = self.model
        if not isinstance(model, OffPolicyAlgorithm) or not hasattr(model.policy, "actor"):
            raise TypeError(
                f"VDSCallback supports the off-policy actor-critics DDPG, TD3, SAC (SB3) and TQC (sb3-contrib), "
                f"got {type(model).__name__}."
            )
        self.curriculum = find_curriculum(model.get_env())
        # The policy's own target clip must fit the env's rewards too (e.g. not (-T, 0) on 0/1 rewards).
        check_target_clip(getattr(model.policy, "target_q_clip", None), self.curriculum, model.gamma)
        normalize_env = model._vec_normalize_env
        if normalize_env is not None and normalize_env.norm_obs:
            raise ValueError(
                "VDSCallback scores candidates on raw observations, but VecNormalize(norm_obs=True) trains the networks on "
                "normalised ones: use VecNormalize(..., norm_obs=False) (reward normalisation only) and normalise "
                "inside the policy instead (sb3_vds.policies.HerTD3Policy, normalize=True)."
            )
        self.ensemble = QEnsemble(
            model.policy,
            gamma=model.gamma,
            n_members=self.ensemble_size,
            hidden_sizes=self.hidden_sizes,
            learning_rate=self.learning_rate,
            tau=self.tau,
            clip_return=self.clip_return,
            clip_range=env_target_clip(self.curriculum, model.gamma) if self.clip_return else None,
        )
        # Seeded from the model's seed, apart from SB3's own streams: same seed, same run.
        self._rng = np.random.default_rng(None if model.seed is None else [model.seed, 0x454E53])
        self.curriculum.selector = ValueDisagreementSelector(self.ensemble, self.disagreement)
        if self.n_candidates is not None:
            self.curriculum.n_candidates = self.n_candidates
        if self._pending_state is not None:
            self._restore(self._pending_state)
            self._pending_state = None
        self._attached_to = model

    # Training ----------------------------------------------------------------------------------------

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, OffPolicyAlgorithm) and self.ensemble is not None and self.curriculum is not None
        # Same condition and count as OffPolicyAlgorithm.learn uses for the policy's training right after.
        if model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
            if model.gradient_steps >= 0:
                gradient_steps = model.gradient_steps
            else:
                gradient_steps = int(self.locals.get("num_collected_steps", 1)) * model.n_envs
            self._update_budget += gradient_steps * self.updates_per_step
            n_updates = int(self._update_budget)
            self._update_budget -= n_updates
            start = time.perf_counter()
            for _ in range(n_updates):
                batch = sample_ensemble_batch(
                    model.replay_buffer,  # type: ignore[arg-type]
                    self.ensemble_size,
                    self.batch_size,
                    self._rng,
                    relabel=self.relabel,
                    env=model._vec_normalize_env,
                )
                self._losses.append(self.ensemble.train_step(batch))
            self.n_ensemble_updates += n_updates
            self.update_seconds += time.perf_counter() - start
        self._log()

    def _log(self) -> None:
        if self._losses:
            self.logger.record("vds/ensemble_loss", float(np.mean(self._losses)))
            self._losses = []
        self.logger.record("vds/ensemble_updates", self.n_ensemble_updates, exclude="tensorboard")
        assert self.curriculum is not None
        stats = self.curriculum.pop_goal_stats()
        if stats:
            for key in stats[0]:
                values = [entry[key] for entry in stats if key in entry]
                if key == "disagreement_max":
                    self.logger.record("vds/disagreement_max", float(np.max(values)))
                else:
                    self.logger.record(f"vds/{key}", float(np.mean(values)))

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
            "relabel": self.relabel,
            "clip_return": self.clip_return,
        }

    def get_state(self) -> dict[str, Any]:
        """Everything a resumed run needs: the configuration, the ensemble (weights, targets, optimiser) and
        the generators of the callback and of the curriculum."""
        if self.ensemble is None or self.curriculum is None:
            raise RuntimeError("VDSCallback has no state before training started (call model.learn first).")
        return {
            "config": self._config(),
            "ensemble": self.ensemble.state_dict(),
            "optimizer": self.ensemble.optimizer.state_dict(),
            "rng_state": self._rng.bit_generator.state,
            "curriculum": self.curriculum.get_curriculum_state(),
            "n_ensemble_updates": self.n_ensemble_updates,
            "update_budget": self._update_budget,
        }

    def _restore(self, state: dict[str, Any]) -> None:
        assert self.ensemble is not None and self.curriculum is not None
        self.ensemble.load_state_dict(state["ensemble"])
        self.ensemble.optimizer.load_state_dict(state["optimizer"])
        self._rng.bit_generator.state = state["rng_state"]
        self.curriculum.set_curriculum_state(state["curriculum"])
        if self.n_candidates is not None:
            self.curriculum.n_candidates = self.n_candidates  # the callback's setting (overridable at load) wins
        self.n_ensemble_updates = int(state["n_ensemble_updates"])
        self._update_budget = float(state["update_budget"])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Store the curriculum state in the model's zip, next to what ``model.save(path)`` wrote.

        Call it after ``model.save(path)`` (which rewrites the zip); ``Model.load`` ignores the entry.

        :param path: the model's file (``.zip`` is added if missing, as SB3 does)
        """
        path = _zip_path(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} does not exist: call model.save(path) first, then vds_callback.save(path).")
        buffer = io.BytesIO()
        th.save(self.get_state(), buffer)
        with zipfile.ZipFile(path) as archive:
            entries = {name: archive.read(name) for name in archive.namelist() if name != STATE_ENTRY}
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for name, data in entries.items():
                archive.writestr(name, data)
            archive.writestr(STATE_ENTRY, buffer.getvalue())

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: BaseAlgorithm | None = None, **kwargs: Any) -> VDSCallback:
        """Rebuild the callback saved by :meth:`save`; with ``model``, attach it now so that the restored
        selector already chooses the goals of the first episode of the next ``learn``.

        :param path: the model's file
        :param model: the loaded model (``Model.load(path, env=VecGoalCurriculum(...))``)
        :param kwargs: settings to override (``disagreement`` is required if it was a callable)
        :return: the callback, to pass to ``model.learn(..., reset_num_timesteps=False)``
        """
        path = _zip_path(path)
        with zipfile.ZipFile(path) as archive:
            if STATE_ENTRY not in archive.namelist():
                raise ValueError(f"{path} holds no VDS state: it was saved without vds_callback.save(path).")
            state = th.load(io.BytesIO(archive.read(STATE_ENTRY)), weights_only=False)
        config = {**state["config"], **kwargs}
        if config["disagreement"] is None:
            raise ValueError("The saved disagreement function was a callable: pass disagreement=... to VDSCallback.load.")
        callback = cls(**config)
        callback._pending_state = state
        if model is not None:
            # The next learn() resets the env before callbacks start: attached now, the restored selector
            # already chooses those goals.
            callback.init_callback(model)
        return callback


def _zip_path(path: str | os.PathLike[str]) -> str:
    path = os.fspath(path)
    return path if path.endswith(".zip") else path + ".zip"


__getattr__ = module_getattr(__name__, ("PAPER_VDS_KWARGS",))
