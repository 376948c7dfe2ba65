"""What a training run is made of, built new or restored from its checkpoint (the CLI's building blocks).

:func:`build_run` makes the envs, the model and the curriculum's callback of a :class:`~sb3_vds.tools.naming.Method`;
:func:`restore_run` makes the same from a run directory's checkpoint, every random stream where it stopped;
:func:`summarize_run` writes the finished run's ``summary.json``. ``python -m sb3_vds.train`` is these three
calls around ``model.learn``.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from sb3_vds.common.buffers import grow_replay_buffer
from sb3_vds.common.random_state import read_random_state, set_random_state
from sb3_vds.common.signals import ignore_stop_signals
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.registry import make_curriculum_callback, registered_curriculum
from sb3_vds.curricula.wrapper import VecGoalCurriculum
from sb3_vds.envs.goal_sources import CurriculumGoalWrapper
from sb3_vds.envs.seeded_resets import seed_resets_where_needed
from sb3_vds.her.presets import ENV_DEFAULTS, algorithm_class, ensure_env_registered, her_kwargs
from sb3_vds.tools.eval_checkpoint import EvalCheckpointCallback, run_counters
from sb3_vds.tools.machine import cpu_model
from sb3_vds.tools.naming import Method, format_method
from sb3_vds.tools.run_dir import (
    CHOSEN_GOALS_FILE,
    FINAL_MODEL_FILE,
    FINAL_MODEL_TMP_FILE,
    LEGACY_RANDOM_STATE_FILE,
    MODEL_FILE,
    RANDOM_STATE_FILE,
    REPLAY_BUFFER_FILE,
    RunDirectory,
    fsync_dir,
    fsync_file,
    rename_counters,
)


def _time_limit(max_episode_steps: int | None) -> dict[str, Any]:
    # gym.make(env_id, max_episode_steps=T) adds a TimeLimit and records T in the env's spec (what HER's safeguard reads).
    return {} if max_episode_steps is None else {"env_kwargs": {"max_episode_steps": int(max_episode_steps)}}


def make_train_env(
    env_id: str, n_envs: int, seed: int, vec_env: str = "dummy", max_episode_steps: int | None = None
) -> VecGoalCurriculum:
    """The curriculum-wrapped training vec env (subprocesses get :class:`~sb3_vds.CurriculumGoalWrapper`).

    :param env_id: a registered goal env
    :param n_envs: parallel envs
    :param seed: the run's seed
    :param vec_env: ``"dummy"`` or ``"subproc"``
    :param max_episode_steps: a time limit in place of the env's own (``--max-episode-steps``), or None
    :return: the training env
    """
    ensure_env_registered(env_id)
    limit = _time_limit(max_episode_steps)
    if vec_env == "subproc":
        venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv, wrapper_class=_goal_wrappers, **limit)
    else:
        venv = make_vec_env(
            env_id, n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv, wrapper_class=seed_resets_where_needed, **limit
        )
    return VecGoalCurriculum(venv)


def _goal_wrappers(env: gym.Env) -> gym.Env:
    """A subprocess env's wrappers: seeded resets where needed, beneath the curriculum's goal wrapper (called in
    the subprocess, which leaves SIGINT and SIGTERM to the run: sb3_vds.tools.stopping)."""
    ignore_stop_signals()
    return CurriculumGoalWrapper(seed_resets_where_needed(env))


#: Where the evaluation envs' seeds start, apart from the training envs' (``seed + rank``).
EVAL_SEEDS_FROM = 10_000


def eval_seed(seed: int, n_envs: int) -> int:
    """The seed of a run's first evaluation env (``make_vec_env`` gives env i this plus i): each training seed a
    block of ``n_envs`` of its own, so that no two seeds evaluate on the same env's episodes (``seed + 10000`` gave
    seeds s and s + 1 nine of ten eval envs' episodes in common). The methods of one seed share their episodes.

    :param seed: the run's seed
    :param n_envs: the evaluation envs
    :return: the first evaluation env's seed
    """
    return EVAL_SEEDS_FROM + seed * n_envs


def make_eval_env(env_id: str, n_envs: int, seed: int, max_episode_steps: int | None = None) -> VecEnv:
    """The evaluation vec env: the env's own goal distribution, seeded apart from training and from every other
    seed's evaluation (:func:`eval_seed`), with the training env's time limit (``max_episode_steps``, None: the
    env's own)."""
    return make_vec_env(
        env_id,
        n_envs=n_envs,
        seed=eval_seed(seed, n_envs),
        wrapper_class=seed_resets_where_needed,
        **_time_limit(max_episode_steps),
    )


@dataclass
class RunParts:
    """A run's model and callbacks, new or restored.

    :param model: the model
    :param curriculum_callback: the curriculum's callback, VDS or MEGA (None for uniform goals)
    :param wall_offset: training seconds of the run before this process
    :param eval_offset: evaluation seconds of the run before this process
    :param counters_since: the step the time counters start at (0 unless an old checkpoint lacked them)
    :param segments: the processes that trained the run so far, one :func:`training_segment` each (a checkpoint
        from before sb3_vds recorded them gives one of unknown version and CPU for its steps)
    """

    model: OffPolicyAlgorithm
    curriculum_callback: CurriculumCallback | None
    wall_offset: float = 0.0
    eval_offset: float = 0.0
    counters_since: int = 0
    segments: list[dict[str, Any]] = field(default_factory=list)

    def start_segment(self, version: str) -> None:
        """Record that this process trains the run on from the model's step (call it only if it trains)."""
        self.segments.append(training_segment(self.model.num_timesteps, version))

    def eval_callback(self, run_dir: RunDirectory, eval_env: VecEnv, **kwargs: Any) -> EvalCheckpointCallback:
        """The run's :class:`~sb3_vds.tools.eval_checkpoint.EvalCheckpointCallback` (``kwargs``: its other arguments)."""
        return EvalCheckpointCallback(
            run_dir=run_dir,
            eval_env=eval_env,
            curriculum_callback=self.curriculum_callback,
            wall_offset=self.wall_offset,
            eval_offset=self.eval_offset,
            segments=self.segments,
            **kwargs,
        )


def training_segment(from_timesteps: int, version: str) -> dict[str, Any]:
    """One process's part of a run: the step it began at, its sb3_vds version and CPU model (wall-clock figures
    compare only between runs trained wholly on one CPU model, and each version may train differently)."""
    return {"from_timesteps": int(from_timesteps), "sb3_vds_version": version, "cpu": cpu_model()}


def segments_cpu(segments: list[dict[str, Any]]) -> str:
    """The CPU model a run trained on, from its segments: one name, or the distinct ones in order joined by
    ``" + "`` (a part whose CPU went unrecorded is ``unrecorded``), so that only a run trained wholly on one
    model compares with another trained on it."""
    models = list(dict.fromkeys(segment.get("cpu") or "unrecorded" for segment in segments))
    return " + ".join(models) if models else cpu_model()


def build_run(
    method: Method, env: VecGoalCurriculum, env_id: str, seed: int, max_episode_steps: int, buffer_size: int | None = None
) -> RunParts:
    """A new model and curriculum callback for ``method`` on ``env``.

    :param method: what to train
    :param env: the training env
    :param env_id: its id
    :param seed: the model's seed
    :param max_episode_steps: T, the episode length
    :param buffer_size: the replay buffer's size (None: the configuration's)
    :return: the run's parts
    """
    n_actions = int(np.prod(env.action_space.shape))  # type: ignore[arg-type]
    # The envs sb3_vds ships keep the presets' fixed -1/0 settings (their benchmarks' runs); any other goal env's
    # target clip, episode length and learning_starts follow the env itself (its rewards may be 0/1).
    follow = None if env_id in ENV_DEFAULTS else env
    kwargs = her_kwargs(
        method.algo,
        max_episode_steps,
        her=method.her,
        config=method.config,
        n_actions=n_actions,
        env=follow,
        clip_return=method.clip_return,
    )
    if buffer_size is not None:
        kwargs["buffer_size"] = buffer_size
    if method.tau is not None:
        kwargs["tau"] = method.tau
    if method.net_arch is not None:
        kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), "net_arch": list(method.net_arch)}
    model = algorithm_class(method.algo)(env=env, seed=seed, verbose=0, **kwargs)
    return RunParts(model, curriculum_callback(method))


def curriculum_callback(method: Method) -> CurriculumCallback | None:
    """The callback that trains ``method``'s curriculum (:mod:`sb3_vds.curricula.registry`); None for uniform goals."""
    return make_curriculum_callback(method.curriculum, **method.curriculum_kwargs())


def _load(path: str, what: str, load: Any) -> Any:
    try:
        return load()
    except pickle.UnpicklingError as error:
        raise ValueError(
            f"{path} ({what}) holds more than data ({error}): it was not written by sb3_vds, and is not loaded, "
            "because reading it could run code; resume from a copy you trust, or start again with --overwrite."
        ) from error
    except Exception as error:
        raise ValueError(
            f"{path} ({what}) cannot be read ({type(error).__name__}: {error}): the checkpoint is damaged; "
            "resume from a copy, or start again with --overwrite."
        ) from error


def restore_run(
    run_dir: RunDirectory,
    meta: dict[str, Any],
    method: Method,
    env: VecGoalCurriculum,
    eval_env: VecEnv,
    buffer_size: int | None = None,
) -> RunParts:
    """The model, curriculum callback, counters and random streams of ``run_dir``'s checkpoint.

    :param run_dir: the run's directory (its checkpoint already recovered, see ``RunDirectory.recover_checkpoint``)
    :param meta: the checkpoint's metadata
    :param method: what the run trains (its curriculum says whether there is a VDS or MEGA state to load)
    :param env: the training env
    :param eval_env: the evaluation env (its random streams are restored too)
    :param buffer_size: a larger replay buffer to grow the checkpoint's to (budgets raised past the first)
    :return: the run's parts
    """
    model_path = run_dir.checkpoint_file(MODEL_FILE)
    algo_class = algorithm_class(method.algo)
    model = _load(model_path, "the checkpoint's model", lambda: algo_class.load(model_path, env=env))
    buffer_path = run_dir.checkpoint_file(REPLAY_BUFFER_FILE)
    _load(buffer_path, "the checkpoint's replay buffer", lambda: model.load_replay_buffer(buffer_path))
    if buffer_size is not None and model.replay_buffer is not None:
        # A budget raised past the buffer the run was sized for (benchmarks size buffers to the budget).
        grow_replay_buffer(model.replay_buffer, buffer_size, model.num_timesteps)
        model.buffer_size = max(model.buffer_size, buffer_size)
    callback: CurriculumCallback | None = None
    # A curriculum registered without a callback (uniform goals) has no state to load.
    callback_class = registered_curriculum(method.curriculum).callback
    if callback_class is not None:
        what = f"the checkpoint's {callback_class.STATE_NAME} state"
        callback = _load(model_path, what, lambda: callback_class.load(model_path, model=model))
    run_dir.trim_evaluations(int(meta["timesteps"]))
    parts = RunParts(model, callback, wall_offset=float(meta["wall_seconds"]))
    # A checkpoint from before sb3_vds recorded the segments: its steps were trained on an unrecorded CPU.
    parts.segments = list(meta.get("segments") or ([{"from_timesteps": 0}] if int(meta["timesteps"]) > 0 else []))
    counters = None if meta.get("counters") is None else rename_counters(meta["counters"])
    if counters is None:
        # A checkpoint from before sb3_vds recorded them: the counters start at this step.
        parts.counters_since = int(meta["timesteps"])
    else:
        parts.eval_offset = float(counters["eval_seconds"])
        if callback is not None:
            callback.update_seconds = float(counters["curriculum_update_seconds"])
        for key in env.timings:
            env.timings[key] = float(counters[f"curriculum_{key}_seconds"])
        goals_path = run_dir.checkpoint_file(CHOSEN_GOALS_FILE)
        env.chosen_goals = list(_load(goals_path, "the checkpoint's chosen goals", lambda: np.load(goals_path)))
    state_path = run_dir.checkpoint_file(RANDOM_STATE_FILE)
    if not os.path.exists(state_path):  # a checkpoint of sb3_vds < 0.6
        state_path = run_dir.checkpoint_file(LEGACY_RANDOM_STATE_FILE)
    state = _load(state_path, "the checkpoint's random streams", lambda: read_random_state(state_path))
    set_random_state(model, eval_env, state)
    return parts


def summarize_run(
    run_dir: RunDirectory,
    method: Method,
    env_id: str,
    seed: int,
    model: BaseAlgorithm,
    parts: RunParts,
    eval_callback: EvalCheckpointCallback,
    env: VecGoalCurriculum,
    version: str,
) -> dict[str, Any]:
    """Write and return the finished run's ``summary.json`` (keys: ``sb3_vds.tools.run_dir.SUMMARY_FIELDS``)."""
    summary: dict[str, Any] = {
        "method": format_method(method),
        "env": env_id,
        "seed": seed,
        "timesteps": model.num_timesteps,
        "wall_seconds": eval_callback.wall_seconds(),
        **run_counters(eval_callback.total_eval_seconds(), parts.curriculum_callback, env),
        # 0 unless the run resumed a checkpoint that lacked the counters: they cover the steps after this one.
        "counters_since_timesteps": parts.counters_since,
        # The version that finished the run; a resumed run's earlier parts may have used others (``segments``).
        "sb3_vds_version": version,
        # The CPU model(s) that trained it: wall-clock figures compare only on one CPU model.
        "cpu": segments_cpu(parts.segments),
    }
    if len(parts.segments) > 1:
        summary["segments"] = parts.segments
    if env.has_attr("is_reachable") and env.chosen_goals:
        # Mazes: the share of training goals the curriculum chose that cannot be reached (MazeC's centre).
        reachable = env.env_method("is_reachable", np.array(env.chosen_goals), indices=[0])[0]
        summary["unreachable_goal_share"] = float(1.0 - np.mean(reachable))
    run_dir.write_summary(summary)
    return summary


def save_final_model(run_dir: RunDirectory, model: BaseAlgorithm, curriculum: CurriculumCallback | None) -> str:
    """Save ``final_model.zip`` (with the curriculum's state) into the run directory.

    :param run_dir: the run's directory
    :param model: the trained model
    :param curriculum: the curriculum's callback, whose state goes into the zip (None: uniform goals)
    :return: the file's path
    """
    path = run_dir.file(FINAL_MODEL_FILE)
    tmp = run_dir.file(FINAL_MODEL_TMP_FILE)
    if os.path.lexists(tmp):
        os.unlink(tmp)  # SB3's save opens the path as it is: never through a link planted there
    model.save(tmp)
    if curriculum is not None:
        curriculum.save(tmp)
    # As atomic_write: on disk before the rename, so that a crash leaves the old file or the whole new one.
    fsync_file(tmp)
    os.replace(tmp, path)
    fsync_dir(run_dir.path)
    return path
