"""What every curriculum's callback shares: building its curriculum (:class:`~sb3_vds.curricula.base.Curriculum`)
when it attaches to the model and handing it to the model's ``VecGoalCurriculum``, following ``model.set_env``,
choosing deferred goals right before their episodes' first action, logging the chosen goals' statistics, and keeping
the callback's state in the model's zip.

:class:`~sb3_vds.VDSCallback` (value disagreement) and :class:`~sb3_vds.MEGACallback` (MEGA/OMEGA) are
subclasses: each builds its curriculum and what it learns from the replay buffer in
:meth:`CurriculumCallback._setup`, trains that during the run, and says what its state is.
"""

from __future__ import annotations

import inspect
import io
import os
import warnings
import zipfile
from typing import IO, Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_vds.common.atomic_files import atomic_write
from sb3_vds.common.rollouts import rollout_ends, wait_for_first_episode
from sb3_vds.common.sb3_internals import check_sb3_version, last_observations, vec_normalize_env
from sb3_vds.curricula.base import Curriculum
from sb3_vds.curricula.state import env_signature, read_state, zip_path
from sb3_vds.curricula.wrapper import VecGoalCurriculum, find_curriculum


class CurriculumCallback(BaseCallback):
    """Base class of the callbacks that build a curriculum for the model and feed it (see the module's docstring).

    A subclass gives :meth:`_setup`, which builds its curriculum for the model; the class names its state in the
    model's zip after itself unless it says otherwise (``AchievedGoalCallback``: ``achievedgoal_curriculum.pt``). Its
    saved state is its :meth:`_config` and the wrapper's generator; a curriculum that learns more saves more
    (:meth:`get_state`, :meth:`_restore`).

    :param verbose: verbosity
    """

    #: The callback's entry in the model's zip.
    STATE_ENTRY: ClassVar[str]
    #: How messages name the curriculum's state (``"The VDS state of ..."``).
    STATE_NAME: ClassVar[str]
    #: How messages name an instance (``"vds_callback.save(path)"``).
    HANDLE: ClassVar[str]
    #: What goes on when a saved state is loaded into a model with another number of envs.
    CARRIED_STATE: ClassVar[str] = "the curriculum's generator"
    #: Prefix of the logged goal statistics.
    LOG_PREFIX: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        short = cls.__name__.removesuffix("Callback") or cls.__name__
        for attribute, default in (
            ("STATE_NAME", short),
            ("STATE_ENTRY", f"{short.lower()}_curriculum.pt"),
            ("HANDLE", f"{short.lower()}_callback"),
            ("LOG_PREFIX", short.lower()),
        ):
            if attribute not in vars(cls) and not any(attribute in vars(base) for base in cls.__mro__[1:-1]):
                setattr(cls, attribute, default)

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        #: The model's goal-setting vec env, once attached.
        self.goal_env: VecGoalCurriculum | None = None
        #: The curriculum this callback built for the model (:meth:`_setup`), once attached.
        self.curriculum: Curriculum | None = None
        self._rng = np.random.default_rng()
        self._attached_to: BaseAlgorithm | None = None
        self._pending_state: dict[str, Any] | None = None
        self._pending_path: str | None = None
        #: Wall-clock seconds the callback spends on its own models (VDS: the ensemble's updates; MEGA: the
        #: density refits), apart from the curriculum's own timings.
        self.update_seconds = 0.0
        # Whether an episode has ended (training may start), and whether the wait for one was warned about.
        self._episode_ended = False
        self._warned_wait = False

    # Set-up ------------------------------------------------------------------------------------------

    def _init_callback(self) -> None:
        name = type(self).__name__
        if self._attached_to is self.model:
            goal_env = find_curriculum(self.model.get_env(), name)
            if goal_env is not self.goal_env:
                self._reattach(goal_env)
            return
        model = self.model
        check_sb3_version()
        if not isinstance(model, OffPolicyAlgorithm) or not hasattr(model.policy, "actor"):
            raise TypeError(
                f"{name} supports the off-policy actor-critics DDPG, TD3, SAC (SB3) and TQC (sb3-contrib), "
                f"got {type(model).__name__}."
            )
        self.goal_env = find_curriculum(model.get_env(), name)
        self.curriculum = self._setup(model)
        self._install(self.goal_env)
        if self._pending_state is not None:
            self._restore(self._pending_state)
            self._pending_state = None
        self._attached_to = model

    def _setup(self, model: OffPolicyAlgorithm) -> Curriculum:
        """Build the callback's parts and its curriculum for ``model`` (once, at the first attachment).

        :param model: the model
        :return: the curriculum
        """
        raise NotImplementedError

    def _install(self, goal_env: VecGoalCurriculum) -> None:
        """Hand the curriculum to ``goal_env``, which chooses the goals with it from now on."""
        assert self.curriculum is not None
        self._check_normalization()
        goal_env.use(self.curriculum)

    def _reattach_summary(self, goal_env: VecGoalCurriculum) -> str:
        """What the warning about ``model.set_env`` says the callback now does."""
        raise NotImplementedError

    def _check_normalization(self) -> None:
        normalize_env = vec_normalize_env(self.model)  # type: ignore[arg-type]
        if normalize_env is not None and normalize_env.norm_obs:
            raise ValueError(
                f"{type(self).__name__} scores candidates on raw observations, but VecNormalize(norm_obs=True) trains the "
                "networks on normalised ones: use VecNormalize(..., norm_obs=False) (reward normalisation only) and "
                "normalise inside the policy instead (sb3_vds.her.policies.HerTD3Policy, normalize=True)."
            )

    def _reattach(self, goal_env: VecGoalCurriculum) -> None:
        """Follow ``model.set_env``: choose the new env's goals with the same curriculum."""
        self._install(goal_env)
        already = len(goal_env.chosen_goals) + len(goal_env.pending_goals())
        earlier = (
            f"; the {already} goals it chose before (learn() resets the env before callbacks start) were its "
            f"own curriculum's: call {self.HANDLE}.init_callback(model) right after set_env to score those too"
            if already
            else ""
        )
        warnings.warn(
            f"{type(self).__name__}: the model's env changed (model.set_env): {self._reattach_summary(goal_env)}{earlier}.",
            UserWarning,
        )
        self.goal_env = goal_env

    # Goal timing -------------------------------------------------------------------------------------

    def _choose_deferred(self, *copies: dict[str, np.ndarray] | None) -> None:
        """Choose the goals the curriculum deferred.

        :param copies: SB3's observation dicts of that step, updated alike (see ``choose_deferred_goals``)
        """
        assert self.goal_env is not None
        self.goal_env.choose_deferred_goals(*copies)

    def _on_step(self) -> bool:
        # Goals of episodes begun at this step are chosen right before their first action, by the networks as
        # they are then: now within a rollout, after the rollout's training at its last step (the original
        # HER/VDS loop chose them after each cycle's training; SB3's auto-reset comes before it).
        if not rollout_ends(self.locals):
            self._choose_deferred(self.locals.get("new_obs"))
        return True

    def _on_rollout_start(self) -> None:
        self._choose_deferred(*last_observations(self.model))  # type: ignore[arg-type]

    def on_rollout_end(self) -> None:
        """Before the curriculum's own rollout end (and the model's training): postpone training while no episode has
        ended (:func:`~sb3_vds.common.rollouts.wait_for_first_episode`: envs without a time limit)."""
        if not self._episode_ended and isinstance(self.model, OffPolicyAlgorithm):
            postponing = self.model.num_timesteps > self.model.learning_starts
            self._episode_ended = wait_for_first_episode(self.model, warn=not self._warned_wait)
            self._warned_wait = self._warned_wait or (postponing and not self._episode_ended)
        super().on_rollout_end()

    def _on_rollout_end(self) -> None:
        self._log_goal_stats()

    def _log_goal_stats(self) -> None:
        """Log the mean of each statistic of the goals chosen since the last call (maxima of ``*_max`` keys)."""
        assert self.goal_env is not None
        stats = self.goal_env.pop_goal_stats()
        keys = list(dict.fromkeys(key for entry in stats for key in entry))
        for key in keys:
            values = [entry[key] for entry in stats if key in entry]
            value = float(np.max(values)) if key.endswith("_max") else float(np.mean(values))
            self.logger.record(f"{self.LOG_PREFIX}/{key}", value)

    # Save / load -------------------------------------------------------------------------------------

    def _config(self) -> dict[str, Any]:
        """The callback's settings, as ``load`` passes them back to its constructor (subclasses)."""
        return {}

    def get_state(self) -> dict[str, Any]:
        """Everything a resumed run needs: the settings and the wrapper's generator (subclasses add their parts)."""
        if self.goal_env is None:
            raise RuntimeError(f"{type(self).__name__} has no state before training started (call model.learn first).")
        return {
            "config": self._config(),
            "curriculum": self.goal_env.get_curriculum_state(),
            "env": env_signature(self.goal_env),
        }

    def _check_env(self, saved: dict[str, Any], source: str) -> None:
        """Raise unless the saved state's env is this model's; warn if only the number of envs differs."""
        assert self.goal_env is not None
        current = env_signature(self.goal_env)
        fix = (
            f"load it into a model of the env it was saved with: "
            f"Model.load(path, env=VecGoalCurriculum(make_vec_env({saved['env_id']!r}, n_envs={saved['n_envs']})))"
        )
        if saved["env_id"] is not None and current["env_id"] is not None and saved["env_id"] != current["env_id"]:
            raise ValueError(f"{source} was saved on {saved['env_id']}, the model's env is {current['env_id']}: {fix}.")
        for key in ("observation_space", "action_space"):
            if saved[key] != current[key]:
                raise ValueError(
                    f"{source} was saved with the {key.replace('_', ' ')} {saved[key]}, the model's env has {current[key]}: "
                    f"{fix}."
                )
        if saved["n_envs"] != current["n_envs"]:
            warnings.warn(
                f"{source} was saved with {saved['n_envs']} envs, the model's env has {current['n_envs']}: "
                f"{self.CARRIED_STATE} go on, but the goal sequence is not the one the saved run would have drawn.",
                UserWarning,
            )

    def _state_source(self) -> str:
        return f"The {self.STATE_NAME} state of {self._pending_path}" if self._pending_path else f"The {self.STATE_NAME} state"

    def _restore(self, state: dict[str, Any]) -> None:
        """Put a saved state back into the attached callback (subclasses restore their parts)."""
        assert self.goal_env is not None
        self._check_env(state["env"], self._state_source())
        self.goal_env.set_curriculum_state(state["curriculum"])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Store the curriculum state in the model's zip, next to what ``model.save(path)`` wrote.

        Call it after ``model.save(path)`` (which rewrites the zip); ``Model.load`` ignores the entry.

        :param path: the model's file (``.zip`` is added if missing, as SB3 does)
        """
        path = zip_path(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path} does not exist: call model.save(path) first, then {self.HANDLE}.save(path).")
        buffer = io.BytesIO()
        th.save(self.get_state(), buffer)
        with zipfile.ZipFile(path) as archive:
            entries = {name: archive.read(name) for name in archive.namelist() if name != self.STATE_ENTRY}

        def write(file: IO[bytes]) -> None:
            with zipfile.ZipFile(file, "w", compression=zipfile.ZIP_DEFLATED) as archive:
                for name, data in entries.items():
                    archive.writestr(name, data)
                archive.writestr(self.STATE_ENTRY, buffer.getvalue())

        # A new zip beside the old, renamed over it: a kill or a full disk mid-write leaves the model as saved.
        atomic_write(path, write, binary=True)

    @classmethod
    def _read_state(cls, path: str) -> dict[str, Any]:
        """The saved state in the model's zip at ``path``, checked."""
        return read_state(
            path,
            entry=cls.STATE_ENTRY,
            keys=("config", "curriculum", "env"),
            config_keys=(),
            name=cls.STATE_NAME,
            writer=cls.__name__,
        )

    @classmethod
    def _check_overrides(cls, state: dict[str, Any], kwargs: dict[str, Any], path: str) -> None:
        """Refuse overrides the saved state cannot take (VDS: the ensemble's architecture)."""

    @classmethod
    def _check_config(cls, config: dict[str, Any]) -> None:
        """Refuse a configuration that lacks what could not be saved (a callable)."""

    @classmethod
    def load(cls, path: str | os.PathLike[str], model: BaseAlgorithm | None = None, **kwargs: Any) -> Any:
        """Rebuild the callback saved by :meth:`save`; with ``model``, attach it now so that the restored
        selector already chooses the goals of the first episode of the next ``learn``.

        :param path: the model's file
        :param model: the loaded model (``Model.load(path, env=VecGoalCurriculum(...))``)
        :param kwargs: settings to override (callables that could not be saved are required)
        :return: the callback, to pass to ``model.learn(..., reset_num_timesteps=False)``
        """
        path = zip_path(path)
        state = cls._read_state(path)
        cls._check_overrides(state, kwargs, path)
        settings = set(inspect.signature(cls).parameters)
        unknown = sorted(set(kwargs) - settings)
        if unknown:
            raise TypeError(f"{cls.__name__}.load: unknown settings {unknown}; the ones it can override: {sorted(settings)}.")
        config = {**state["config"], **kwargs}
        cls._check_config(config)
        callback = cls(**config)
        callback._pending_state = state
        callback._pending_path = path
        if model is not None:
            # The next learn() resets the env before callbacks start: attached now, the restored selector
            # already chooses those goals.
            callback.init_callback(model)
        return callback
