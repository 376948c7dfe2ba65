"""Training CLI: ``python -m sb3_vds.train --env MazeB-v0 --algo ddpg --sampler vds``.

Counts (``--timesteps``, ``--eval-freq``, ``--checkpoint-freq``) are environment steps, whatever the
number of envs. Evaluation runs on a separate env with the environment's own uniform goal distribution
(never the curriculum's goals) and writes ``evaluations.csv`` in the log directory; checkpoints (model,
replay buffer, curriculum state and every random stream) let ``--resume`` continue an interrupted run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pickle
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import CSVOutputFormat, KVWriter, Logger, make_output_format
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import sb3_vds  # registers the mazes
from sb3_vds.buffers import grow_replay_buffer
from sb3_vds.callback import PAPER_VDS_KWARGS, VDSCallback, find_curriculum
from sb3_vds.envs import MazeEnv
from sb3_vds.evaluation import evaluate_success
from sb3_vds.goal_sources import CurriculumGoalWrapper
from sb3_vds.heatmaps import HeatmapCallback
from sb3_vds.presets import ALGORITHMS, algorithm_class, her_paper_kwargs, paper_n_envs, sb3_plain_kwargs
from sb3_vds.random_state import get_random_state, set_random_state
from sb3_vds.samplers import DISAGREEMENT_FUNCTIONS
from sb3_vds.wrapper import VecGoalCurriculum


@dataclass(frozen=True)
class EnvDefaults:
    """Per-env defaults of the CLI (the paper's settings; budgets sized for its figures)."""

    timesteps: int
    max_episode_steps: int
    eval_freq: int = 5_000


#: The paper's environments with their episode length T and a default budget in env steps.
ENV_DEFAULTS: dict[str, EnvDefaults] = {
    "MazeA-v0": EnvDefaults(100_000, 50),
    "MazeB-v0": EnvDefaults(100_000, 50),
    "MazeC-v0": EnvDefaults(100_000, 50),
    "FetchReach-v4": EnvDefaults(20_000, 50, 2_000),
    "FetchPush-v4": EnvDefaults(1_000_000, 50, 10_000),
    "FetchPickAndPlace-v4": EnvDefaults(1_000_000, 50, 10_000),
    "FetchSlide-v4": EnvDefaults(1_000_000, 50, 10_000),
    "HandReach-v3": EnvDefaults(2_000_000, 50, 20_000),
    "HandManipulateBlock-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulateBlockRotateParallel-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulateBlockRotateXYZ-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulateBlockRotateZ-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulateEgg-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulateEggRotate-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulatePen-v1": EnvDefaults(2_000_000, 100, 20_000),
    "HandManipulatePenRotate-v1": EnvDefaults(2_000_000, 100, 20_000),
}

CHECKPOINT_DIR = "checkpoint"
#: The checkpoint's record of every goal the curriculum chose so far (MazeC's infeasible share).
CHOSEN_GOALS_FILE = "chosen_goals.npy"
#: The checkpoint's random streams (see :func:`~sb3_vds.random_state.get_random_state`).
RANDOM_STATE_FILE = "random_state.pkl"


def run_counters(eval_seconds: float, vds: VDSCallback | None, curriculum: VecGoalCurriculum) -> dict[str, float]:
    """Seconds spent on evaluation, ensemble updates and each part of the goal choice so far."""
    return {
        "eval_seconds": eval_seconds,
        "vds_update_seconds": vds.update_seconds if vds is not None else 0.0,
        **{f"curriculum_{key}_seconds": value for key, value in curriculum.timings.items()},
    }


EVAL_FIELDS = ("timesteps", "success_rate", "success_rate_all", "mean_return", "wall_seconds")


def ensure_env_registered(env_id: str) -> None:
    """Register gymnasium-robotics' envs when a Fetch or Hand id is asked for (the mazes are already)."""
    if env_id not in gym.registry:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    if env_id not in gym.registry:
        raise ValueError(f"Unknown env {env_id!r}; known defaults: {sorted(ENV_DEFAULTS)}.")


def episode_steps(env_id: str) -> int:
    """T of a registered env (from the defaults table, else its spec)."""
    if env_id in ENV_DEFAULTS:
        return ENV_DEFAULTS[env_id].max_episode_steps
    ensure_env_registered(env_id)
    steps = gym.spec(env_id).max_episode_steps
    if steps is None:
        raise ValueError(f"{env_id} has no max_episode_steps; goal envs need a time limit.")
    return int(steps)


def make_train_env(env_id: str, n_envs: int, seed: int, vec_env: str = "dummy") -> VecGoalCurriculum:
    """The curriculum-wrapped training vec env (subprocesses get :class:`CurriculumGoalWrapper`)."""
    ensure_env_registered(env_id)
    if vec_env == "subproc":
        venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv, wrapper_class=CurriculumGoalWrapper)
    else:
        venv = make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv)
    return VecGoalCurriculum(venv)


class EvalCheckpointCallback(BaseCallback):
    """Evaluate every ``eval_freq`` env steps into ``evaluations.csv`` and checkpoint every ``checkpoint_freq``.

    :param log_dir: run directory
    :param eval_env: evaluation vec env (uniform goals)
    :param eval_freq: env steps between evaluations
    :param n_eval_episodes: episodes per evaluation
    :param checkpoint_freq: env steps between checkpoints, each written at the first rollout start at or after
        its step, once that step's transitions are stored and trained on (0: only at the end)
    :param vds_callback: the VDS callback whose state goes into checkpoints, if any
    :param wall_offset: wall-clock seconds of the run before this process (resume)
    :param eval_offset: evaluation seconds of the run before this process (resume)
    :param run_config: the run's arguments, stored with checkpoints
    """

    def __init__(
        self,
        log_dir: str,
        eval_env: VecEnv,
        eval_freq: int,
        n_eval_episodes: int,
        checkpoint_freq: int,
        vds_callback: VDSCallback | None,
        wall_offset: float = 0.0,
        run_config: dict[str, Any] | None = None,
        eval_offset: float = 0.0,
    ) -> None:
        super().__init__()
        self.log_dir = log_dir
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_eval_episodes = n_eval_episodes
        self.checkpoint_freq = checkpoint_freq
        self.vds_callback = vds_callback
        self.wall_offset = wall_offset
        self.eval_offset = eval_offset
        self.run_config = run_config or {}
        self.eval_seconds = 0.0
        self._start = time.perf_counter()
        self._next_eval = 0
        self._next_checkpoint = 0

    def wall_seconds(self) -> float:
        """Training wall-clock so far, evaluation excluded, across resumes."""
        return self.wall_offset + time.perf_counter() - self._start - self.eval_seconds

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        steps = self.model.num_timesteps
        self._next_eval = (steps // self.eval_freq + 1) * self.eval_freq
        if self.checkpoint_freq > 0:
            self._next_checkpoint = (steps // self.checkpoint_freq + 1) * self.checkpoint_freq

    def _on_step(self) -> bool:
        steps = self.model.num_timesteps
        if steps >= self._next_eval:
            self.evaluate()
            self._next_eval += self.eval_freq
        return True

    def _on_rollout_start(self) -> None:
        # Checkpoint here, not in on_step: SB3 stores a step's transitions only after on_step returns (a
        # checkpoint there lacks the step that ends each env's episode, and a resume truncates it), and it
        # trains on the cycle after the rollout ends (a resume would skip those gradient steps).
        if self.checkpoint_freq > 0 and self.model.num_timesteps >= self._next_checkpoint:
            self.checkpoint()
            steps = self.model.num_timesteps
            self._next_checkpoint = (steps // self.checkpoint_freq + 1) * self.checkpoint_freq

    def evaluate(self) -> dict[str, float]:
        """Run an evaluation now, append it to ``evaluations.csv`` and log it under ``eval/``."""
        start = time.perf_counter()
        result = evaluate_success(self.model, self.eval_env, self.n_eval_episodes)
        self.eval_seconds += time.perf_counter() - start
        row = {"timesteps": self.model.num_timesteps, **result, "wall_seconds": round(self.wall_seconds(), 2)}
        path = os.path.join(self.log_dir, "evaluations.csv")
        new_file = not os.path.exists(path)
        with open(path, "a", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=EVAL_FIELDS)
            if new_file:
                writer.writeheader()
            writer.writerow(row)
        for key, value in result.items():
            self.logger.record(f"eval/{key}", value)
        # As SB3's EvalCallback does: the row says its step, which a resume's ContinuedCSVOutputFormat reads.
        self.logger.record("time/total_timesteps", self.model.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.model.num_timesteps)
        if self.verbose or self.run_config.get("verbose", 1):
            print(
                f"[{self.model.num_timesteps} steps] eval success {result['success_rate']:.2f} "
                f"(return {result['mean_return']:.1f}, {row['wall_seconds']:.0f}s)",
                flush=True,
            )
        return result

    def checkpoint(self) -> None:
        """Write model, replay buffer and curriculum state to ``checkpoint/`` (atomically replaced)."""
        target = os.path.join(self.log_dir, CHECKPOINT_DIR)
        tmp = target + ".tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        os.makedirs(tmp)
        model_path = os.path.join(tmp, "model.zip")
        self.model.save(model_path)
        if self.vds_callback is not None:
            self.vds_callback.save(model_path)
        self.model.save_replay_buffer(os.path.join(tmp, "replay_buffer.pkl"))  # type: ignore[attr-defined]
        curriculum = find_curriculum(self.model.get_env())
        # Chosen goals and time counters cover the whole run, so that a resumed run's summary does too.
        np.save(os.path.join(tmp, CHOSEN_GOALS_FILE), np.array(curriculum.chosen_goals))
        with open(os.path.join(tmp, RANDOM_STATE_FILE), "wb") as file:
            pickle.dump(get_random_state(self.model, self.eval_env), file)
        meta = {
            "timesteps": self.model.num_timesteps,
            "wall_seconds": self.wall_seconds(),
            "counters": run_counters(self.eval_offset + self.eval_seconds, self.vds_callback, curriculum),
            "config": self.run_config,
        }
        with open(os.path.join(tmp, "meta.json"), "w") as file:
            json.dump(meta, file, indent=1)
        old = target + ".old"
        shutil.rmtree(old, ignore_errors=True)
        if os.path.exists(target):
            os.rename(target, old)
        os.rename(tmp, target)
        shutil.rmtree(old, ignore_errors=True)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The CLI's arguments."""
    parser = argparse.ArgumentParser(prog="python -m sb3_vds.train", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="MazeA-v0", help="gymnasium id (mazes, Fetch -v4, Hand)")
    parser.add_argument("--algo", default="ddpg", choices=ALGORITHMS)
    parser.add_argument("--sampler", default="vds", choices=("vds", "uniform"), help="vds: VDSCallback; uniform: plain HER")
    parser.add_argument("--no-her", action="store_true", help="plain DictReplayBuffer instead of HerReplayBuffer")
    parser.add_argument(
        "--config", default="paper", choices=("paper", "sb3"), help="paper: original HER settings; sb3: plain SB3"
    )
    parser.add_argument("--timesteps", type=_positive_int, default=None, help="env steps (default: per env, see ENV_DEFAULTS)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--n-envs",
        type=_positive_int,
        default=None,
        help="parallel training envs (default: the checkpoint's on --resume, else the paper's: 2 for ddpg/td3, 1 for sac/tqc)",
    )
    parser.add_argument("--vec-env", default="dummy", choices=("dummy", "subproc"))
    parser.add_argument(
        "--log-dir", default=None, help="run directory (default: runs/<env>_<method>_s<seed>, variants in brackets)"
    )
    parser.add_argument("--eval-freq", type=_positive_int, default=None, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=_positive_int, default=100)
    parser.add_argument("--eval-envs", type=_positive_int, default=10, help="parallel envs of the evaluation")
    parser.add_argument(
        "--checkpoint-freq",
        type=_non_negative_int,
        default=None,
        help="env steps between checkpoints (default: eval freq; 0: at the end)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue from the run directory's last checkpoint (the options that define the run must match it)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace the run already in --log-dir (default: refuse)")
    parser.add_argument("--vds-preset", default="default", choices=("default", "paper"), help="paper: PAPER_VDS_KWARGS")
    parser.add_argument("--ensemble-size", type=_positive_int, default=None)
    parser.add_argument("--n-candidates", type=_positive_int, default=None)
    parser.add_argument("--disagreement", default=None, choices=sorted(DISAGREEMENT_FUNCTIONS))
    parser.add_argument("--ensemble-hidden", type=_positive_int, nargs="+", default=None, help="hidden sizes, e.g. 64 64")
    parser.add_argument("--ensemble-batch", type=_positive_int, default=None, help="transitions per member and update")
    parser.add_argument("--ensemble-updates-per-step", type=float, default=None)
    parser.add_argument("--heatmap-freq", type=_non_negative_int, default=0, help="mazes + VDS: env steps between heatmaps")
    parser.add_argument("--tau", type=float, default=None, help="override the config's Polyak tau (SB3 convention)")
    parser.add_argument(
        "--buffer-size",
        type=_positive_int,
        default=None,
        help=(
            "replay buffer size (default: the config's, 1e6 for ddpg/td3, 2e6 for sac/tqc); "
            "with --resume, a larger one grows the checkpoint's buffer"
        ),
    )
    parser.add_argument("--torch-threads", type=_positive_int, default=1)
    parser.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--verbose", type=int, default=1)
    return parser


#: VDS options as ``(argument, label)``: a given one becomes part of the method's name (``ddpg+her+vds[k=5]``).
VDS_VARIANT_LABELS = (
    ("ensemble_size", "k"),
    ("n_candidates", "n"),
    ("disagreement", "f"),
    ("ensemble_hidden", "hidden"),
    ("ensemble_batch", "batch"),
    ("ensemble_updates_per_step", "u"),
)

#: Options that define what a run trains: ``--resume`` refuses a value that differs from the checkpoint's
#: (an option left out, None here, keeps the checkpoint's; ``--n-envs`` is taken from it).
RUN_DEFINING_OPTIONS = (
    "env",
    "algo",
    "sampler",
    "no_her",
    "config",
    "seed",
    "n_envs",
    "tau",
    "vds_preset",
    *(name for name, _ in VDS_VARIANT_LABELS),
)


class UsageError(ValueError):
    """Arguments that cannot train the run asked for; the message names the option to change."""


def _label_value(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "x".join(str(item) for item in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _given_vds_options(args: argparse.Namespace) -> list[tuple[str, str, Any]]:
    """The VDS options given on the command line, as ``(argument, label, value)``."""
    return [(name, label, getattr(args, name)) for name, label in VDS_VARIANT_LABELS if getattr(args, name) is not None]


def method_name(args: argparse.Namespace) -> str:
    """The run's method spelled as its combination, e.g. ``ddpg+her+vds``, with the options that change
    what it trains in brackets, e.g. ``ddpg+her+vds[k=5,f=tanh]`` or ``ddpg+her[sb3]`` (the run's default
    directory name and its line in ``sb3_vds.plot``).

    :param args: the parsed arguments
    :return: the method's name
    """
    parts = [args.algo] + ([] if args.no_her else ["her"]) + (["vds"] if args.sampler == "vds" else [])
    variant = ["sb3"] if args.config == "sb3" else []
    if args.tau is not None:
        variant.append(f"tau={_label_value(args.tau)}")
    if args.sampler == "vds":
        variant += ["paper-ensemble"] if args.vds_preset == "paper" else []
        variant += [f"{label}={_label_value(value)}" for _, label, value in _given_vds_options(args)]
    name = "+".join(parts)
    return f"{name}[{','.join(variant)}]" if variant else name


def check_args(args: argparse.Namespace) -> None:
    """Refuse option combinations that would be ignored or fail later, naming the option to change.

    :param args: the parsed arguments
    """
    if args.sampler != "vds":
        given = [name for name, _, _ in _given_vds_options(args)]
        given += ["vds_preset"] if args.vds_preset != "default" else []
        given += ["heatmap_freq"] if args.heatmap_freq > 0 else []
        if given:
            flags = ", ".join(_flag(name) for name in given)
            raise UsageError(
                f"{flags}: only --sampler vds has an ensemble to set, this run is --sampler {args.sampler}: "
                "drop it or use --sampler vds."
            )
    if args.tau is not None and not 0.0 < args.tau <= 1.0:
        raise UsageError(f"--tau {args.tau}: the Polyak coefficient (SB3 convention) must be in (0, 1].")
    if args.resume and args.overwrite:
        raise UsageError("--resume continues the run in --log-dir and --overwrite replaces it: pass one of them.")


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _spell(name: str, value: Any) -> str:
    """How an option's value reads on the command line (``--no-her``, ``--ensemble-hidden 64 64``)."""
    if isinstance(value, bool):
        return _flag(name) if value else f"no {_flag(name)}"
    if isinstance(value, (list, tuple)):
        return f"{_flag(name)} {' '.join(str(item) for item in value)}"
    return f"{_flag(name)} {value}" if value is not None else f"no {_flag(name)}"


def check_resume(args: argparse.Namespace, meta: dict[str, Any], log_dir: str) -> None:
    """Refuse a ``--resume`` whose run-defining options differ from those the checkpoint was trained with:
    they would be ignored (the model and ensemble come from the checkpoint) or train another method on the
    same results.

    :param args: the parsed arguments (``--n-envs`` already filled in by :func:`run_config`)
    :param meta: the checkpoint's ``meta.json``
    :param log_dir: the run directory (for the message)
    """
    saved = meta.get("config") or {}
    for name in RUN_DEFINING_OPTIONS:
        value = getattr(args, name)
        # argparse and meta.json both give lists for --ensemble-hidden, so == compares those too.
        if name not in saved or value is None or value == saved[name]:
            continue
        raise UsageError(
            f"--resume: {_spell(name, value)} differs from the checkpoint in {log_dir}, trained with "
            f"{_spell(name, saved[name])}: pass that to continue the run, or train a new one in another --log-dir."
        )


def vds_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """VDSCallback arguments from the preset and the explicit options."""
    kwargs: dict[str, Any] = dict(PAPER_VDS_KWARGS) if args.vds_preset == "paper" else {}
    options = {
        "ensemble_size": args.ensemble_size,
        "n_candidates": args.n_candidates,
        "disagreement": args.disagreement,
        "hidden_sizes": args.ensemble_hidden,
        "batch_size": args.ensemble_batch,
        "updates_per_step": args.ensemble_updates_per_step,
    }
    kwargs.update({key: value for key, value in options.items() if value is not None})
    return kwargs


def _complete_checkpoint(log_dir: str) -> str | None:
    """The newest complete checkpoint directory of ``log_dir``: ``checkpoint/``, or, when a process was killed
    between :meth:`EvalCheckpointCallback.checkpoint`'s two renames, the ``.tmp`` it had finished (its
    ``meta.json`` is written last) or else the ``.old`` it had moved aside."""
    target = os.path.join(log_dir, CHECKPOINT_DIR)
    for candidate in (target, target + ".tmp", target + ".old"):
        if os.path.exists(os.path.join(candidate, "meta.json")):
            return candidate
    return None


def recover_checkpoint(log_dir: str) -> None:
    """Finish the checkpoint swap a killed process left half-done, so that ``checkpoint/`` is the newest
    complete checkpoint (call only from the process that owns the run).

    :param log_dir: the run's log directory
    """
    target = os.path.join(log_dir, CHECKPOINT_DIR)
    found = _complete_checkpoint(log_dir)
    if found is None or found == target:
        return
    shutil.rmtree(target, ignore_errors=True)
    os.rename(found, target)
    shutil.rmtree(target + ".old", ignore_errors=True)


def read_checkpoint(log_dir: str) -> dict[str, Any] | None:
    """The metadata of the checkpoint a ``--resume`` in ``log_dir`` starts from (``timesteps``, ``wall_seconds``,
    ``counters``, ``config``), half-done swaps included (see :func:`recover_checkpoint`).

    :param log_dir: the run's log directory
    :return: the metadata, or None when the directory holds no checkpoint
    """
    found = _complete_checkpoint(log_dir)
    if found is None:
        return None
    with open(os.path.join(found, "meta.json")) as file:
        return json.load(file)


def _trim_evaluations(log_dir: str, timesteps: int) -> None:
    """Drop evaluation rows newer than the checkpoint being resumed (they will be redone)."""
    path = os.path.join(log_dir, "evaluations.csv")
    if not os.path.exists(path):
        return
    with open(path, newline="") as file:
        rows = [row for row in csv.DictReader(file) if int(row["timesteps"]) <= timesteps]
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=EVAL_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


#: SB3's CSV log of the training statistics, in the log directory.
PROGRESS_FILE = "progress.csv"


class ContinuedCSVOutputFormat(CSVOutputFormat):
    """SB3's CSV log of a resumed run: the rows its checkpoint covers are kept, and the new rows follow them.

    SB3's own format opens the file with ``"w+"``, which would drop the earlier part of the run. Rows logged
    after the checkpoint (by a process that was stopped before its next one) are dropped: they will be redone.

    :param filename: the CSV file to continue; a missing one is started afresh
    :param timesteps: the checkpoint's step count (``time/total_timesteps``) that the run resumes from
    """

    def __init__(self, filename: str, timesteps: int) -> None:
        header: list[str] = []
        rows: list[list[str]] = []
        if os.path.exists(filename):
            with open(filename, newline="") as file:
                reader = csv.reader(file)
                header = next(reader, [])
                rows = list(reader)
        super().__init__(filename)
        if "time/total_timesteps" in header:
            column = header.index("time/total_timesteps")
            # Rows are in step order; one without a step (a dump that recorded none) stays with those before it.
            later = [i for i, row in enumerate(rows) if len(row) > column and row[column] and float(row[column]) > timesteps]
            rows = rows[: later[0]] if later else rows
        if header:
            # SB3's writer rewrites these lines, padded, when a later row brings new keys.
            writer = csv.writer(self.file, lineterminator="\n")
            writer.writerow(header)
            writer.writerows(rows)
            self.file.flush()
        self.keys = header


def make_logger(log_dir: str, formats: Sequence[str], resumed_at: int | None = None) -> Logger:
    """SB3's logger writing ``formats`` to ``log_dir``; a resumed run continues its ``progress.csv``.

    :param log_dir: the run's log directory
    :param formats: SB3's output format names, e.g. ``["csv", "tensorboard"]``
    :param resumed_at: the checkpoint's step count when the run resumes one, else None (a new log)
    :return: the logger, for ``model.set_logger``
    """
    os.makedirs(log_dir, exist_ok=True)
    outputs: list[KVWriter] = [
        ContinuedCSVOutputFormat(os.path.join(log_dir, PROGRESS_FILE), resumed_at)
        if name == "csv" and resumed_at is not None
        else make_output_format(name, log_dir)
        for name in formats
    ]
    return Logger(log_dir, outputs)


def _restore_random_state(checkpoint: str, model: BaseAlgorithm, eval_env: VecEnv, verbose: int) -> None:
    path = os.path.join(checkpoint, RANDOM_STATE_FILE)
    if not os.path.exists(path):
        if verbose:
            print(f"{checkpoint} predates {RANDOM_STATE_FILE}: the random streams start again from the seed", flush=True)
        return
    with open(path, "rb") as file:
        set_random_state(model, eval_env, pickle.load(file))


def _restore_counters(
    meta: dict[str, Any], checkpoint: str, vds: VDSCallback | None, curriculum: VecGoalCurriculum
) -> tuple[float, int]:
    """Put a checkpoint's counters and chosen goals back; return (evaluation seconds, step they start at)."""
    counters = meta.get("counters")
    if counters is None:
        # A checkpoint from before sb3_vds recorded them: the counters start at this step.
        return 0.0, int(meta["timesteps"])
    if vds is not None:
        vds.update_seconds = float(counters["vds_update_seconds"])
    for key in curriculum.timings:
        curriculum.timings[key] = float(counters[f"curriculum_{key}_seconds"])
    curriculum.chosen_goals = list(np.load(os.path.join(checkpoint, CHOSEN_GOALS_FILE)))
    return float(counters["eval_seconds"]), 0


def run_config(args: argparse.Namespace, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """Fill in ``args``' defaults that depend on other arguments; return the run's configuration to record.

    :param args: the parsed arguments (completed in place)
    :param meta: the checkpoint's ``meta.json`` when resuming
    :return: the configuration stored with checkpoints
    """
    if args.n_envs is None:
        # A resumed run keeps the envs its replay buffer was filled by; a new one gets the paper's number.
        saved = (meta or {}).get("config", {}).get("n_envs")
        args.n_envs = int(saved) if saved is not None else paper_n_envs(args.algo)
    return {**vars(args), "method": method_name(args)}


#: What a run writes into its directory (``--overwrite`` removes them first).
RUN_OUTPUTS = ("evaluations.csv", PROGRESS_FILE, "summary.json", "final_model.zip", "heatmaps", CHECKPOINT_DIR)


def _clear_run(log_dir: str) -> None:
    for name in RUN_OUTPUTS:
        path = os.path.join(log_dir, name)
        for candidate in (path, path + ".tmp", path + ".old") if name == CHECKPOINT_DIR else (path,):
            if os.path.isdir(candidate):
                shutil.rmtree(candidate)
            elif os.path.exists(candidate):
                os.remove(candidate)


def _prepare_log_dir(args: argparse.Namespace, log_dir: str) -> dict[str, Any] | None:
    """The checkpoint's metadata to resume from, or None for a new run; never lets a new run delete an old one."""
    if args.resume:
        recover_checkpoint(log_dir)
        meta = read_checkpoint(log_dir)
        if meta is None:
            # Evaluations without a checkpoint cannot be continued: the new run replaces them.
            if args.verbose:
                print(f"No checkpoint in {log_dir}: starting a new run", flush=True)
            _clear_run(log_dir)
        return meta
    if args.overwrite:
        _clear_run(log_dir)
    elif os.path.exists(os.path.join(log_dir, "evaluations.csv")) or read_checkpoint(log_dir) is not None:
        raise UsageError(
            f"{log_dir} already holds a run: pass --resume to continue it, --overwrite to replace it, or another --log-dir."
        )
    return None


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train (or resume) one run as described by ``args``; return a summary.

    :param args: the parsed arguments of :func:`build_parser`
    :return: the run's summary (also written to ``summary.json``)
    """
    check_args(args)
    th.set_num_threads(args.torch_threads)
    ensure_env_registered(args.env)
    defaults = ENV_DEFAULTS.get(args.env, EnvDefaults(100_000, episode_steps(args.env)))
    total = args.timesteps if args.timesteps is not None else defaults.timesteps
    eval_freq = args.eval_freq if args.eval_freq is not None else defaults.eval_freq
    checkpoint_freq = args.checkpoint_freq if args.checkpoint_freq is not None else eval_freq
    log_dir = args.log_dir or os.path.join("runs", f"{args.env}_{method_name(args)}_s{args.seed}")
    os.makedirs(log_dir, exist_ok=True)
    meta = _prepare_log_dir(args, log_dir)
    config = run_config(args, meta)
    if meta is not None:
        check_resume(args, meta, log_dir)

    env = make_train_env(args.env, args.n_envs, args.seed, args.vec_env)
    eval_env = make_vec_env(args.env, n_envs=min(args.eval_envs, args.eval_episodes), seed=args.seed + 10_000)
    algo_class = algorithm_class(args.algo)
    eval_offset, counters_since = 0.0, 0
    vds: VDSCallback | None = None
    if meta is not None:
        checkpoint = os.path.join(log_dir, CHECKPOINT_DIR)
        model = algo_class.load(os.path.join(checkpoint, "model.zip"), env=env)
        model.load_replay_buffer(os.path.join(checkpoint, "replay_buffer.pkl"))
        if args.buffer_size is not None and model.replay_buffer is not None:
            # A budget raised past the buffer the run was sized for (benchmarks size buffers to the budget).
            grow_replay_buffer(model.replay_buffer, args.buffer_size, model.num_timesteps)
            model.buffer_size = max(model.buffer_size, args.buffer_size)
        if args.sampler == "vds":
            vds = VDSCallback.load(os.path.join(checkpoint, "model.zip"), model=model)
        _trim_evaluations(log_dir, int(meta["timesteps"]))
        wall_offset = float(meta["wall_seconds"])
        eval_offset, counters_since = _restore_counters(meta, checkpoint, vds, env)
        _restore_random_state(checkpoint, model, eval_env, args.verbose)
        if args.verbose:
            print(f"Resuming {log_dir} at {model.num_timesteps} steps", flush=True)
    else:
        T = defaults.max_episode_steps
        if args.config == "paper":
            kwargs = her_paper_kwargs(args.algo, T, her=not args.no_her)
        else:
            kwargs = sb3_plain_kwargs(args.algo, T, her=not args.no_her, n_actions=int(np.prod(env.action_space.shape)))  # type: ignore[arg-type]
        if args.buffer_size is not None:
            kwargs["buffer_size"] = args.buffer_size
        if args.tau is not None:
            kwargs["tau"] = args.tau
        model = algo_class(env=env, seed=args.seed, verbose=0, **kwargs)
        vds = VDSCallback(**vds_kwargs(args)) if args.sampler == "vds" else None
        wall_offset = 0.0
    formats = ["csv"] + (["tensorboard"] if args.tensorboard else [])
    model.set_logger(make_logger(log_dir, formats, None if meta is None else int(meta["timesteps"])))
    eval_cb = EvalCheckpointCallback(
        log_dir, eval_env, eval_freq, args.eval_episodes, checkpoint_freq, vds, wall_offset, config, eval_offset
    )
    callbacks: list[BaseCallback] = [eval_cb] if vds is None else [vds, eval_cb]
    maze = eval_env.envs[0].unwrapped if isinstance(eval_env, DummyVecEnv) else None
    if args.heatmap_freq > 0 and vds is not None and isinstance(maze, MazeEnv):
        callbacks.append(HeatmapCallback(vds, maze, os.path.join(log_dir, "heatmaps"), args.heatmap_freq))
    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=CallbackList(callbacks),
            reset_num_timesteps=meta is None,
            progress_bar=args.progress_bar,
            log_interval=10,
        )
        eval_cb.checkpoint()
    else:
        eval_cb.init_callback(model)  # nothing left to train: the checkpoint is already at the budget
    model.save(os.path.join(log_dir, "final_model.zip"))
    if vds is not None:
        vds.save(os.path.join(log_dir, "final_model.zip"))
    summary = {
        "method": method_name(args),
        "env": args.env,
        "seed": args.seed,
        "timesteps": model.num_timesteps,
        "wall_seconds": eval_cb.wall_seconds(),
        **run_counters(eval_cb.eval_offset + eval_cb.eval_seconds, vds, env),
        # 0 unless the run resumed a checkpoint that lacked the counters: they cover the steps after this one.
        "counters_since_timesteps": counters_since,
        # The version that finished the run; a resumed run's earlier parts may have used others.
        "sb3_vds_version": sb3_vds.__version__,
    }
    if env.has_attr("is_reachable") and env.chosen_goals:
        # Mazes: the share of training goals the curriculum chose that cannot be reached (MazeC's centre).
        reachable = env.env_method("is_reachable", np.array(env.chosen_goals), indices=[0])[0]
        summary["infeasible_goal_share"] = float(1.0 - np.mean(reachable))
    with open(os.path.join(log_dir, "summary.json"), "w") as file:
        json.dump(summary, file, indent=1)
    env.close()
    eval_env.close()
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_vds.train``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = run(args)
    except UsageError as error:
        parser.error(str(error))
    if args.verbose:
        print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
