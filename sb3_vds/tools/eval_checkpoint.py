"""``EvalCheckpointCallback``: a run's evaluations on uniform goals and its resumable checkpoints."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.buffers import replay_buffer_bytes
from sb3_vds.common.evaluation import evaluate_success
from sb3_vds.common.random_state import dump_random_state, get_random_state
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.wrapper import VecGoalCurriculum, find_curriculum
from sb3_vds.tools.run_dir import (
    CHOSEN_GOALS_FILE,
    MODEL_FILE,
    RANDOM_STATE_FILE,
    REPLAY_BUFFER_FILE,
    RunDirectory,
    atomic_write,
)


def run_counters(eval_seconds: float, vds: CurriculumCallback | None, curriculum: VecGoalCurriculum) -> dict[str, float]:
    """Seconds spent on evaluation, the curriculum's own training and each part of the goal choice so far.

    :param eval_seconds: evaluation seconds of the whole run
    :param vds: the curriculum's callback (VDS, MEGA), if any: its ``update_seconds`` (VDS's ensemble updates,
        MEGA's and OMEGA's density fits) are ``curriculum_update_seconds``
    :param curriculum: the training env's curriculum
    :return: the counters, as ``summary.json`` and the checkpoint's metadata name them
    """
    return {
        "eval_seconds": eval_seconds,
        "curriculum_update_seconds": vds.update_seconds if vds is not None else 0.0,
        **{f"curriculum_{key}_seconds": value for key, value in curriculum.timings.items()},
    }


class EvalCheckpointCallback(BaseCallback):
    """Evaluate every ``eval_freq`` env steps into ``evaluations.csv`` and checkpoint every ``checkpoint_freq``.

    Both happen at the first rollout start at or after their step (and at the end of training), after the
    training SB3 does at the end of the rollout before it.

    :param run_dir: the run's directory
    :param eval_env: evaluation vec env (uniform goals)
    :param eval_freq: env steps between evaluations, each run at the first rollout start at or after its step
    :param n_eval_episodes: episodes per evaluation
    :param checkpoint_freq: env steps between checkpoints, each written at the first rollout start at or after
        its step, once that step's transitions are stored and trained on (0: only at the end)
    :param curriculum_callback: the curriculum's callback (VDS, MEGA) whose state goes into checkpoints, if any
    :param run_config: the run's arguments, stored with checkpoints
    :param wall_offset: wall-clock seconds of the run before this process (resume)
    :param eval_offset: evaluation seconds of the run before this process (resume)
    :param segments: the processes that have trained the run, this one included
        (:func:`sb3_vds.tools.experiment.training_segment`), stored with checkpoints
    :param stop_requested: asked at each rollout start: True writes a checkpoint (unless one was just written) and
        stops training before the rollout's first step is taken (:mod:`sb3_vds.tools.stopping`); :attr:`stopped`
        says it did
    :param verbose: 1 prints each evaluation's result
    """

    def __init__(
        self,
        *,
        run_dir: RunDirectory,
        eval_env: VecEnv,
        eval_freq: int,
        n_eval_episodes: int,
        checkpoint_freq: int,
        curriculum_callback: CurriculumCallback | None = None,
        run_config: dict[str, Any] | None = None,
        wall_offset: float = 0.0,
        eval_offset: float = 0.0,
        segments: list[dict[str, Any]] | None = None,
        stop_requested: Callable[[], bool] | None = None,
        verbose: int = 1,
    ) -> None:
        super().__init__(verbose)
        self.run_dir = run_dir
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_eval_episodes = n_eval_episodes
        self.checkpoint_freq = checkpoint_freq
        self.curriculum_callback = curriculum_callback
        self.run_config = run_config or {}
        self.wall_offset = wall_offset
        self.eval_offset = eval_offset
        self.segments = [] if segments is None else segments
        self.eval_seconds = 0.0
        self._start = time.perf_counter()
        self._next_eval = 0
        self._next_checkpoint = 0
        self.stop_requested = stop_requested
        self.stopped = False
        #: The step of the last checkpoint this process wrote, or of the one it resumed from.
        self.checkpointed_at: int | None = None

    def wall_seconds(self) -> float:
        """Training wall-clock so far, evaluation excluded, across resumes."""
        return self.wall_offset + time.perf_counter() - self._start - self.eval_seconds

    def total_eval_seconds(self) -> float:
        """Evaluation seconds of the whole run, across resumes."""
        return self.eval_offset + self.eval_seconds

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        steps = self.model.num_timesteps
        if steps > 0 and self.checkpointed_at is None:
            self.checkpointed_at = steps  # a resumed run: its checkpoint is at this step
        self._next_eval = (steps // self.eval_freq + 1) * self.eval_freq
        if self.checkpoint_freq > 0:
            self._next_checkpoint = (steps // self.checkpoint_freq + 1) * self.checkpoint_freq

    def _on_step(self) -> bool:
        # False stops SB3's loop before it stores the step (the checkpoint was written at the rollout start).
        return not self.stopped

    def _evaluate_if_due(self) -> None:
        # At a rollout start (or the end of training), after the training SB3 does at the rollout's end: the
        # row labelled with a step evaluates the policy trained on every transition up to it, so that the
        # last row is the final model.
        if self.model.num_timesteps >= self._next_eval:
            self.evaluate()
            self._next_eval = (self.model.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def _on_training_end(self) -> None:
        if not self.stopped:
            self._evaluate_if_due()

    def _on_rollout_start(self) -> None:
        self._evaluate_if_due()
        # Checkpoint here, not in on_step: SB3 stores a step's transitions only after on_step returns (a
        # checkpoint there lacks the step that ends each env's episode, and a resume truncates it), and it
        # trains on the cycle after the rollout ends (a resume would skip those gradient steps).
        if self.checkpoint_freq > 0 and self.model.num_timesteps >= self._next_checkpoint:
            self.checkpoint()
            steps = self.model.num_timesteps
            self._next_checkpoint = (steps // self.checkpoint_freq + 1) * self.checkpoint_freq
        if self.stop_requested is not None and self.stop_requested():
            if self.checkpointed_at != self.model.num_timesteps:
                self.checkpoint()
            self.stopped = True

    def evaluate(self) -> dict[str, float]:
        """Run an evaluation now, add it to ``evaluations.csv`` and log it under ``eval/``."""
        start = time.perf_counter()
        result = evaluate_success(self.model, self.eval_env, self.n_eval_episodes)
        self.eval_seconds += time.perf_counter() - start
        row = {"timesteps": self.model.num_timesteps, **result, "wall_seconds": round(self.wall_seconds(), 2)}
        self.run_dir.append_evaluation(row)
        for key, value in result.items():
            self.logger.record(f"eval/{key}", value)
        # As SB3's EvalCallback does: the row says its step, which a resume's progress.csv reads.
        self.logger.record("time/total_timesteps", self.model.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.model.num_timesteps)
        if self.verbose:
            print(
                f"[{self.model.num_timesteps} steps] eval success {result['success_rate']:.2f} "
                f"(return {result['mean_return']:.1f}, {row['wall_seconds']:.0f}s)",
                flush=True,
            )
        return result

    def checkpoint(self) -> None:
        """Write model, replay buffer, curriculum state and random streams as the run's new checkpoint."""
        curriculum = find_curriculum(self.model.get_env(), type(self).__name__)

        def write_files(directory: str) -> list[str]:
            model_path = os.path.join(directory, MODEL_FILE)
            self.model.save(model_path)
            if self.curriculum_callback is not None:
                self.curriculum_callback.save(model_path)
            self.model.save_replay_buffer(os.path.join(directory, REPLAY_BUFFER_FILE))  # type: ignore[attr-defined]
            # Chosen goals and time counters cover the whole run, so that a resumed run's summary does too.
            goals = np.array(curriculum.chosen_goals)
            atomic_write(os.path.join(directory, CHOSEN_GOALS_FILE), lambda file: np.save(file, goals), binary=True)
            state = get_random_state(self.model, self.eval_env)
            atomic_write(os.path.join(directory, RANDOM_STATE_FILE), lambda file: dump_random_state(state, file))
            return [MODEL_FILE, REPLAY_BUFFER_FILE, CHOSEN_GOALS_FILE, RANDOM_STATE_FILE]

        meta = {
            "timesteps": self.model.num_timesteps,
            "wall_seconds": self.wall_seconds(),
            "counters": run_counters(self.total_eval_seconds(), self.curriculum_callback, curriculum),
            "config": self.run_config,
            "segments": self.segments,
        }
        buffer = getattr(self.model, "replay_buffer", None)
        size_hint = replay_buffer_bytes(buffer) if buffer is not None else None
        self.run_dir.write_checkpoint(write_files, meta, size_hint=size_hint)
        self.checkpointed_at = self.model.num_timesteps
