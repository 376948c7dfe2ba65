"""Training CLI: ``python -m sb3_vds.train --env MazeB-v0 --algo ddpg --curriculum vds``.

Counts (``--timesteps``, ``--eval-freq``, ``--checkpoint-freq``) are environment steps, whatever the
number of envs. Evaluation runs on a separate env with the environment's own uniform goal distribution
(never the curriculum's goals) and writes ``evaluations.csv`` in the run directory; checkpoints (model,
replay buffer, curriculum state and every random stream) let ``--resume`` continue an interrupted run.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import os
import shlex
import signal
import sys
import traceback
import uuid
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_vds
from sb3_vds.common.rollouts import training_cycle
from sb3_vds.curricula.vds.callback import VDSCallback
from sb3_vds.envs import MazeEnv
from sb3_vds.her.presets import ENV_DEFAULTS, ensure_env_registered, env_defaults
from sb3_vds.tools.experiment import (
    RunParts,
    build_run,
    make_eval_env,
    make_train_env,
    restore_run,
    save_final_model,
    summarize_run,
)
from sb3_vds.tools.heatmaps import HeatmapCallback
from sb3_vds.tools.logger import make_logger
from sb3_vds.tools.naming import format_method, old_method_name
from sb3_vds.tools.options import (
    RUN_DEFINING_OPTIONS,
    UsageError,
    build_parser,
    check_args,
    check_recorded_options,
    complete_args,
    method_from_args,
)
from sb3_vds.tools.run_dir import (
    FINAL_MODEL_FILE,
    HEATMAPS_DIR,
    META_FILE,
    RUN_FILE,
    SUMMARY_FILE,
    WRITE_ERRNOS,
    CheckpointWriteError,
    RunDirectory,
    check_checkpoint_meta,
    read_json,
    write_error_message,
)
from sb3_vds.tools.stopping import RunStopped, StopOnSignals

#: The CLI's public names; those of its options live in :mod:`sb3_vds.tools.options` (re-exported here).
__all__ = [
    "RUN_DEFINING_OPTIONS",
    "UsageError",
    "build_parser",
    "check_args",
    "complete_args",
    "main",
    "method_from_args",
    "run",
]


def _prepare(args: argparse.Namespace, run_dir: RunDirectory) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The checkpoint's metadata to resume from (None: a new run) and the configuration the run was started
    with (None: none recorded); never lets a new run delete an old one, and checks every recorded file it acts
    on before it removes anything."""
    if args.resume:
        run_dir.recover_checkpoint()
        meta = run_dir.read_checkpoint_meta()
        if meta is not None:
            problem = run_dir.checkpoint_problem(run_dir.checkpoint, digests=True)
            if problem is not None:
                raise UsageError(
                    f"--resume: {run_dir.checkpoint} {problem}: restore the checkpoint, or pass --overwrite to start again."
                )
            meta_path = run_dir.checkpoint_file(META_FILE)
            check_checkpoint_meta(meta, meta_path)
            saved = check_recorded_options(meta.get("config") or {}, meta_path)
            _check_same_run(run_dir, saved)
            return meta, saved
        damaged = run_dir.damaged_checkpoint()
        started = None if damaged is not None else run_dir.unfinished_start()
        if started is not None:
            started = check_recorded_options(started, run_dir.file(RUN_FILE))
            print(
                f"--resume: {run_dir.path} stopped before its first checkpoint was complete: training it again from "
                "step 0 (same seed, so the same evaluation rows).",
                file=sys.stderr,
                flush=True,
            )
            run_dir.clear()
            return None, started
        if damaged is not None or run_dir.holds_results():
            why = damaged or f"{run_dir.path} holds results but no checkpoint"
            raise UsageError(
                f"--resume: {why}; nothing to continue from: pass --overwrite to replace the run, or another --log-dir."
            )
        if args.verbose:
            print(f"No checkpoint in {run_dir.path}: starting a new run", flush=True)
        return None, None
    if args.overwrite:
        run_dir.clear()
    elif run_dir.holds_results():
        raise UsageError(
            f"{run_dir.path} already holds a run: pass --resume to continue it, --overwrite to replace it, "
            "or another --log-dir."
        )
    return None, None


def _check_same_run(run_dir: RunDirectory, saved: dict[str, Any]) -> None:
    """Refuse a checkpoint that another run wrote (a ``checkpoint/`` copied in): its record is not the directory's."""
    path = run_dir.file(RUN_FILE)
    if not os.path.exists(path):
        return  # the checkpoint is the run's only record
    started = check_recorded_options(read_json(path, "the run's configuration"), path)
    if started.get("run_id") is not None or saved.get("run_id") is not None:
        if started.get("run_id") == saved.get("run_id"):
            return
        differs = f"run {saved.get('run_id')}, not {started.get('run_id')}"
    else:  # runs of sb3_vds < 0.6 have no id: their recorded options must agree
        # (Not the budget: run.json keeps the first one, a resume may have raised it since.)
        keys = [key for key in RUN_DEFINING_OPTIONS if started.get(key) != saved.get(key)]
        if not keys:
            return
        differs = ", ".join(f"{key} {saved.get(key)!r} (run.json: {started.get(key)!r})" for key in keys)
    raise UsageError(
        f"--resume: {run_dir.checkpoint} was written by another run than the one {path} records ({differs}): "
        "put back the run's own checkpoint, or train that run in a directory of its own."
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train (or resume) one run as described by ``args``; return its summary (also in ``summary.json``).

    The run directory is locked for the run's life (:class:`~sb3_vds.tools.run_dir.RunLock`); SIGINT and SIGTERM
    stop it with a checkpoint (:mod:`sb3_vds.tools.stopping`, raising :class:`~sb3_vds.tools.stopping.RunStopped`).

    :param args: the parsed arguments of :func:`build_parser`
    :return: the run's summary
    """
    for module in args.gym_packages:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UsageError(
                f"--gym-packages {module}: cannot import it ({error}): install the package that registers the env, or drop it."
            ) from None
    check_args(args)
    th.set_num_threads(args.torch_threads)
    if args.log_dir is None:
        # The default directory names the new-run defaults; on a copy, so that a resume there still fills the
        # options left out from its checkpoint (not from these defaults, which may differ: --n-envs).
        named = argparse.Namespace(**vars(args))
        complete_args(named, None)
        name = format_method(method_from_args(named))
        args.log_dir = os.path.join("runs", f"{named.env}_{name}_s{named.seed}")
        old = os.path.join("runs", f"{named.env}_{old_method_name(name)}_s{named.seed}")
        if args.resume and not os.path.exists(args.log_dir) and os.path.isdir(old):
            # A run that sb3_vds 0.5 named with its short labels, resumed where it is.
            print(f"sb3_vds: resuming {old}, named by sb3_vds 0.5 ({args.log_dir} in 0.6)", file=sys.stderr)
            args.log_dir = old
    run_dir = RunDirectory(args.log_dir)
    run_dir.prepare()
    with run_dir.lock(), StopOnSignals() as signals:
        return _train(args, run_dir, signals)


def _train(args: argparse.Namespace, run_dir: RunDirectory, signals: StopOnSignals) -> dict[str, Any]:
    meta, saved = _prepare(args, run_dir)
    complete_args(args, saved)
    ensure_env_registered(args.env)
    if args.heatmap_freq > 0:
        probe = gym.make(args.env)
        is_maze = isinstance(probe.unwrapped, MazeEnv)
        probe.close()
        if not is_maze:
            raise UsageError(
                f"--heatmap-freq {args.heatmap_freq}: heatmaps map the goals of sb3_vds's 2-D mazes (MazeA-v0, MazeB-v0, "
                f"MazeC-v0), not {args.env}: drop --heatmap-freq."
            )
    defaults = env_defaults(args.env, args.max_episode_steps)
    if args.env not in ENV_DEFAULTS and args.verbose:
        where = "--max-episode-steps" if args.max_episode_steps is not None else "its spec's time limit"
        print(f"{args.env}: T = {defaults.max_episode_steps} ({where}), {defaults.timesteps} steps by default", flush=True)
    method = method_from_args(args)
    # The budget and the evaluation schedule are recorded as resolved: a resume that leaves them out keeps them.
    args.timesteps = total = args.timesteps if args.timesteps is not None else defaults.timesteps
    args.eval_freq = eval_freq = args.eval_freq if args.eval_freq is not None else defaults.eval_freq
    run_id = (saved or {}).get("run_id") or uuid.uuid4().hex
    config = {**vars(args), "method": format_method(method), "run_id": run_id}
    if meta is None:
        run_dir.write_run_config(config)
    else:
        done = int(meta["timesteps"])
        finished = os.path.exists(run_dir.file(SUMMARY_FILE)) and os.path.exists(run_dir.file(FINAL_MODEL_FILE))
        if total <= done and finished:  # (SB3 trains whole rollouts: a finished run may stand past its budget)
            if args.verbose:
                print(f"{run_dir.path} is finished at its budget, {done} steps: pass --timesteps to train it on.", flush=True)
            return run_dir.read_summary()

    env = make_train_env(args.env, args.n_envs, args.seed, args.vec_env, args.max_episode_steps)
    eval_env = make_eval_env(args.env, min(args.eval_envs, args.eval_episodes), args.seed, args.max_episode_steps)
    try:
        return _learn(args, run_dir, signals, meta, method, config, env, eval_env, total, eval_freq, defaults)
    finally:
        env.close()
        eval_env.close()


def _learn(
    args: argparse.Namespace,
    run_dir: RunDirectory,
    signals: StopOnSignals,
    meta: dict[str, Any] | None,
    method: Any,
    config: dict[str, Any],
    env: Any,
    eval_env: Any,
    total: int,
    eval_freq: int,
    defaults: Any,
) -> dict[str, Any]:
    if meta is not None:
        parts: RunParts = restore_run(run_dir, meta, method, env, eval_env, args.buffer_size)
        if args.verbose:
            print(f"Resuming {run_dir.path} at {parts.model.num_timesteps} steps", flush=True)
    else:
        parts = build_run(method, env, args.env, args.seed, defaults.max_episode_steps, args.buffer_size)
    model = parts.model
    summary_path = run_dir.file(SUMMARY_FILE)
    if meta is not None and total > model.num_timesteps and os.path.exists(summary_path):
        # A finished run trained further: its summary described the shorter run; the new one replaces it.
        os.remove(summary_path)
        print(
            f"--timesteps {total}: training the finished run in {run_dir.path} on from {model.num_timesteps} steps; "
            "its summary.json and final_model.zip are written again at the end.",
            file=sys.stderr,
            flush=True,
        )
    formats = ["csv"] + (["tensorboard"] if args.tensorboard else [])
    model.set_logger(make_logger(run_dir.path, formats, None if meta is None else int(meta["timesteps"])))
    eval_cb = parts.eval_callback(
        run_dir,
        eval_env,
        eval_freq=eval_freq,
        n_eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq if args.checkpoint_freq is not None else eval_freq,
        run_config=config,
        stop_requested=signals.requested,
        verbose=int(args.verbose > 0),
    )
    if isinstance(parts.curriculum_callback, VDSCallback) and args.background_updates != "auto":
        parts.curriculum_callback.background_updates = args.background_updates == "on"
    callbacks: list[BaseCallback] = [eval_cb] if parts.curriculum_callback is None else [parts.curriculum_callback, eval_cb]
    maze = eval_env.envs[0].unwrapped if isinstance(eval_env, DummyVecEnv) else None
    if args.heatmap_freq > 0 and isinstance(maze, MazeEnv):
        callbacks.append(HeatmapCallback(parts.curriculum_callback, maze, run_dir.file(HEATMAPS_DIR), args.heatmap_freq))
    remaining = total - model.num_timesteps
    cycle = training_cycle(model)
    if remaining > 0 and cycle is not None and remaining % cycle:
        end = model.num_timesteps + -(-remaining // cycle) * cycle
        print(
            f"--timesteps {total}: SB3 trains whole rollouts of {cycle} steps ({cycle // args.n_envs} per env between "
            f"updates x {args.n_envs} envs), so the run ends at {end}: pass --timesteps {end} to say so.",
            file=sys.stderr,
            flush=True,
        )
    if remaining > 0:
        parts.start_segment(sb3_vds.__version__)  # in the checkpoints' metadata from here on
        model.learn(
            remaining,
            callback=CallbackList(callbacks),
            reset_num_timesteps=meta is None,
            progress_bar=args.progress_bar,
            log_interval=10,
        )
        if eval_cb.stopped:
            assert signals.received is not None
            raise RunStopped(
                signals.received,
                f"{signal.Signals(signals.received).name}: stopped at {eval_cb.checkpointed_at} steps with a checkpoint; "
                f"continue with: python -m sb3_vds.train --log-dir {shlex.quote(run_dir.path)} --resume",
            )
        eval_cb.checkpoint()
    else:
        eval_cb.init_callback(model)  # nothing left to train: the checkpoint is already at the budget
    save_final_model(run_dir, model, parts.curriculum_callback)
    return summarize_run(run_dir, method, args.env, args.seed, model, parts, eval_cb, env, sb3_vds.__version__)


def _is_write_error(error: OSError, log_dir: str | None) -> bool:
    """Whether ``error`` is a write that a full disk, a quota or a read-only directory refused (exit status 1).

    Python raises a permission error (EACCES) as a :class:`PermissionError`: it counts as a write error only for
    a file of the run directory; elsewhere (an env's data file, a ``--gym-packages`` module) it is a usage error.
    """
    if error.errno not in WRITE_ERRNOS:
        return False
    if error.errno != errno.EACCES:
        return True
    if log_dir is None or error.filename is None:
        return False
    run_dir = os.path.abspath(log_dir)
    path = os.path.abspath(os.fsdecode(error.filename))
    return path == run_dir or path.startswith(run_dir + os.sep)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_vds.train``: exit status 2 and one line for an error (``--debug``: traceback)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = run(args)
    except RunStopped as stopped:
        print(stopped, file=sys.stderr, flush=True)
        return stopped.exit_code
    except KeyboardInterrupt:  # outside the run's handlers (imports, a library's own prompt)
        print("interrupted before the run started: nothing was written.", file=sys.stderr, flush=True)
        return 130
    except OSError as error:
        written = isinstance(error, CheckpointWriteError) or _is_write_error(error, args.log_dir)
        if not written and not isinstance(error, (FileNotFoundError, NotADirectoryError, PermissionError)):
            raise
        if args.debug:
            traceback.print_exc()
        if written:
            message = str(error) if isinstance(error, CheckpointWriteError) else write_error_message(error)
            parser.exit(1, f"{parser.prog}: error: {message}\n")
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    except (ValueError, TypeError, ImportError) as error:
        if args.debug:
            traceback.print_exc()
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    if args.verbose:
        print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
