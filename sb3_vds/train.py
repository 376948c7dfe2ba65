"""Training CLI: ``python -m sb3_vds.train --env MazeB-v0 --algo ddpg --curriculum vds``.

Counts (``--timesteps``, ``--eval-freq``, ``--checkpoint-freq``) are environment steps, whatever the
number of envs. Evaluation runs on a separate env with the environment's own uniform goal distribution
(never the curriculum's goals) and writes ``evaluations.csv`` in the run directory; checkpoints (model,
replay buffer, curriculum state and every random stream) let ``--resume`` continue an interrupted run.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import traceback
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv

import sb3_vds
from sb3_vds.arguments import CommandLineParser, DeprecatedAlias, feature_switch, non_negative_int, positive_int
from sb3_vds.callback import VDSCallback
from sb3_vds.envs import MazeEnv
from sb3_vds.experiment import RunParts, build_run, make_eval_env, make_train_env, restore_run, save_final_model, summarize_run
from sb3_vds.heatmaps import HeatmapCallback
from sb3_vds.logger import make_logger
from sb3_vds.naming import ENSEMBLE_OPTIONS, Method, format_method
from sb3_vds.presets import (
    ALGORITHMS,
    CONFIGS,
    CURRICULA,
    ENSEMBLE_PRESETS,
    ENV_DEFAULTS,
    ensure_env_registered,
    env_defaults,
    paper_n_envs,
)
from sb3_vds.rollouts import training_cycle
from sb3_vds.run_dir import HEATMAPS_DIR, RunDirectory
from sb3_vds.selectors import DISAGREEMENT_FUNCTIONS


class UsageError(ValueError):
    """Arguments that cannot train the run asked for; the message names the option to change."""


#: Deprecated spellings of option values (sb3_vds 0.4), removed in 0.6: ``--config paper`` was the original HER.
_OLD_CONFIG_NAMES = {"paper": "original-her"}


def build_parser() -> argparse.ArgumentParser:
    """The CLI's arguments (``None`` defaults are filled in by :func:`complete_args`)."""
    parser = CommandLineParser(prog="python -m sb3_vds.train", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="MazeA-v0", help="any registered goal env id (sb3_vds's mazes, Fetch, Hand, ...)")
    parser.add_argument("--gym-packages", nargs="+", default=[], metavar="MODULE", help="modules to import that register envs")
    parser.add_argument("--algo", default=None, choices=ALGORITHMS, help="default: ddpg")
    parser.add_argument(
        "--curriculum",
        default=None,
        choices=CURRICULA,
        help="vds (default), uniform (plain HER), mega or omega (MEGA/OMEGA, Pitis et al. 2020)",
    )
    parser.add_argument("--sampler", dest="curriculum", choices=CURRICULA, action=DeprecatedAlias, new="--curriculum")
    parser.add_argument("--no-her", action="store_const", const=True, default=None, help="DictReplayBuffer, no relabelling")
    parser.add_argument(
        "--config",
        default=None,
        choices=(*CONFIGS, *_OLD_CONFIG_NAMES),
        help="default: the benchmarks' baseline (the original HER's stabilisers, tau 0.05); original-her: its exact "
        "settings; sb3: plain SB3",
    )
    parser.add_argument(
        "--timesteps", type=positive_int, default=None, help="env steps (default: per env, presets.ENV_DEFAULTS)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=None, help="default: 0")
    parser.add_argument(
        "--n-envs", type=positive_int, default=None, help="parallel training envs (default: 2 for ddpg/td3, 1 for sac/tqc)"
    )
    parser.add_argument("--vec-env", default="dummy", choices=("dummy", "subproc"))
    parser.add_argument("--log-dir", default=None, help="run directory (default: runs/<env>_<method>_s<seed>)")
    parser.add_argument(
        "--eval-freq", type=positive_int, default=None, help="env steps between evaluations (a resume: the run's)"
    )
    parser.add_argument("--eval-episodes", type=positive_int, default=None, help="default 100 (a resume: the run's)")
    parser.add_argument(
        "--eval-envs", type=positive_int, default=None, help="parallel eval envs (default 10; a resume: the run's)"
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=non_negative_int,
        default=None,
        help="env steps between checkpoints (default: eval freq; 0: at the end)",
    )
    parser.add_argument("--resume", action="store_true", help="continue from the run directory's last checkpoint")
    parser.add_argument("--overwrite", action="store_true", help="replace the run already in --log-dir (default: refuse)")
    presets = sorted(ENSEMBLE_PRESETS)
    parser.add_argument("--ensemble-preset", default=None, choices=presets, help="paper: the paper's ensemble")
    parser.add_argument(
        "--vds-preset", dest="ensemble_preset", choices=presets, action=DeprecatedAlias, new="--ensemble-preset"
    )
    parser.add_argument("--ensemble-size", type=positive_int, default=None)
    parser.add_argument("--n-candidates", type=positive_int, default=None)
    parser.add_argument("--disagreement", default=None, choices=sorted(DISAGREEMENT_FUNCTIONS))
    parser.add_argument("--ensemble-hidden", type=positive_int, nargs="+", default=None, help="hidden sizes, e.g. 64 64")
    parser.add_argument("--ensemble-batch", type=positive_int, default=None, help="transitions per member and update")
    parser.add_argument("--ensemble-updates-per-step", type=float, default=None)
    parser.add_argument(
        "--background-updates",
        default="auto",
        choices=("auto", "on", "off"),
        help="VDS: the ensemble's updates in a process beside the policy's training (same numbers); auto: on a spare core",
    )
    parser.add_argument("--heatmap-freq", type=non_negative_int, default=0, help="mazes: env steps between goal heatmaps")
    parser.add_argument("--tau", type=float, default=None, help="override the configuration's Polyak tau (SB3 convention)")
    parser.add_argument(
        "--buffer-size", type=positive_int, default=None, help="replay buffer size; with --resume, a larger one grows it"
    )
    parser.add_argument("--torch-threads", type=positive_int, default=1)
    parser.add_argument("--progress-bar", action=argparse.BooleanOptionalAction, help="default: on where tqdm, rich are")
    parser.add_argument("--tensorboard", action=argparse.BooleanOptionalAction, help="default: on where tensorboard is")
    parser.add_argument("--verbose", type=int, default=1)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    return parser


#: The ensemble's options as ``(argument, VDSCallback argument)``, in the order of the method name.
_ENSEMBLE_ARGS = tuple((option[2:].replace("-", "_"), name) for name, _, option in ENSEMBLE_OPTIONS)
#: What a run trains, filled in from the checkpoint on ``--resume`` when left out, refused when it differs.
RUN_DEFINING_OPTIONS = (
    *("algo", "curriculum", "no_her", "config", "seed", "tau", "ensemble_preset", "n_envs", "eval_episodes", "eval_envs"),
    *(arg for arg, _ in _ENSEMBLE_ARGS),
)
_NEW_RUN_DEFAULTS: dict[str, Any] = {
    "algo": "ddpg",
    "curriculum": "vds",
    "no_her": False,
    "config": "default",
    "seed": 0,
    "ensemble_preset": "default",
    # Every evaluation row of a run averages the same number of episodes, so a resume keeps the run's.
    "eval_episodes": 100,
    "eval_envs": 10,
}


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _spell(name: str, value: Any) -> str:
    """How an option's value reads on the command line (``--no-her``, ``--ensemble-hidden 64 64``)."""
    if isinstance(value, bool):
        return _flag(name) if value else f"no {_flag(name)}"
    if isinstance(value, (list, tuple)):
        return f"{_flag(name)} {' '.join(str(item) for item in value)}"
    return f"{_flag(name)} {value}" if value is not None else f"no {_flag(name)}"


def complete_args(args: argparse.Namespace, saved: dict[str, Any] | None) -> None:
    """Fill in the options left out: from the checkpoint's configuration on resume, else the defaults.

    A given run-defining option that differs from the checkpoint's raises a :class:`UsageError`.

    :param args: the parsed arguments (completed in place)
    :param saved: the checkpoint's recorded arguments when resuming, else None
    """
    for old, new in vars(args).pop("deprecated_names", ()):  # warned once, and not recorded in run.json
        warnings.warn(f"{old} is deprecated (removed in 0.6): use {new}", DeprecationWarning, stacklevel=2)
    if args.config in _OLD_CONFIG_NAMES:
        new = _OLD_CONFIG_NAMES[args.config]
        warnings.warn(
            f"--config {args.config} is deprecated (removed in 0.6): use --config {new}", DeprecationWarning, stacklevel=2
        )
        args.config = new
    if saved is not None:
        saved = dict(saved)
        saved.setdefault("curriculum", saved.get("sampler"))  # checkpoints of sb3_vds < 0.5
        saved["config"] = _OLD_CONFIG_NAMES.get(saved.get("config"), saved.get("config"))  # type: ignore[arg-type]
        for name in RUN_DEFINING_OPTIONS:
            value = getattr(args, name)
            # argparse and meta.json both give lists for --ensemble-hidden, so == compares those too.
            if value is not None and name in saved and value != saved[name]:
                raise UsageError(
                    f"--resume: {_spell(name, value)} differs from the checkpoint in {args.log_dir}, trained with "
                    f"{_spell(name, saved[name])}: pass that to continue the run, or train a new one in another --log-dir."
                )
            if value is None and name in saved:
                setattr(args, name, saved[name])
        for name in ("eval_freq", "checkpoint_freq"):  # the run's schedule unless changed now
            if getattr(args, name) is None and saved.get(name) is not None:
                setattr(args, name, saved[name])
    for name, default in _NEW_RUN_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    if args.n_envs is None:
        args.n_envs = paper_n_envs(args.algo)


def method_from_args(args: argparse.Namespace) -> Method:
    """The :class:`~sb3_vds.naming.Method` that the (completed) arguments train."""
    ensemble = tuple((name, getattr(args, arg)) for arg, name in _ENSEMBLE_ARGS if getattr(args, arg) is not None)
    if args.curriculum != "vds":
        given = [arg for arg, _ in _ENSEMBLE_ARGS if getattr(args, arg) is not None]
        given += ["ensemble_preset"] if args.ensemble_preset != "default" else []
        if given:
            raise UsageError(
                f"{', '.join(_flag(name) for name in given)}: only --curriculum vds has an ensemble to set, this run is "
                f"--curriculum {args.curriculum}: drop it or use --curriculum vds."
            )
    return Method(
        algo=args.algo,
        her=not args.no_her,
        curriculum=args.curriculum,
        config=args.config,
        tau=args.tau,
        ensemble_preset=args.ensemble_preset,
        ensemble=ensemble,
    )


def check_args(args: argparse.Namespace) -> None:
    """Refuse option values that would fail later, naming the option to change."""
    if args.tau is not None and not 0.0 < args.tau <= 1.0:
        raise UsageError(f"--tau {args.tau}: the Polyak coefficient (SB3 convention) must be in (0, 1].")
    args.progress_bar = feature_switch(args.progress_bar, "--progress-bar", ("tqdm", "rich"))
    args.tensorboard = feature_switch(args.tensorboard, "--tensorboard", ("tensorboard",))
    if args.resume and args.overwrite:
        raise UsageError("--resume continues the run in --log-dir and --overwrite replaces it: pass one of them.")
    if args.ensemble_size is not None and args.ensemble_size < 2:
        raise UsageError(f"--ensemble-size {args.ensemble_size}: a disagreement needs at least 2 members (the paper uses 3).")
    u = args.ensemble_updates_per_step
    if u is not None and not (u >= 0 and u != float("inf")):
        raise UsageError(f"--ensemble-updates-per-step {u}: must be a finite number >= 0 (0.5: every second policy step).")


def _prepare(args: argparse.Namespace, run_dir: RunDirectory) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The checkpoint's metadata to resume from (None: a new run) and the configuration the run was started
    with (None: none recorded); never lets a new run delete an old one."""
    run_dir.prepare()
    if args.resume:
        run_dir.recover_checkpoint()
        meta = run_dir.read_checkpoint_meta()
        if meta is not None:
            return meta, meta.get("config") or {}
        damaged = run_dir.damaged_checkpoint()
        started = None if damaged is not None else run_dir.unfinished_start()
        if started is not None:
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


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Train (or resume) one run as described by ``args``; return its summary (also in ``summary.json``).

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
    defaults = env_defaults(args.env)
    if args.env not in ENV_DEFAULTS and args.verbose:
        print(
            f"{args.env}: T = {defaults.max_episode_steps} (its spec's time limit), {defaults.timesteps} steps by default",
            flush=True,
        )
    if args.log_dir is None:
        # The default directory names the new-run defaults; on a copy, so that a resume there still fills the
        # options left out from its checkpoint (not from these defaults, which may differ: --n-envs).
        named = argparse.Namespace(**vars(args))
        complete_args(named, None)
        args.log_dir = os.path.join("runs", f"{args.env}_{format_method(method_from_args(named))}_s{named.seed}")
    run_dir = RunDirectory(args.log_dir)
    meta, saved = _prepare(args, run_dir)
    complete_args(args, saved)
    method = method_from_args(args)
    total = args.timesteps if args.timesteps is not None else defaults.timesteps
    eval_freq = args.eval_freq if args.eval_freq is not None else defaults.eval_freq
    config = {**vars(args), "method": format_method(method)}
    if meta is None:
        run_dir.write_run_config(config)

    env = make_train_env(args.env, args.n_envs, args.seed, args.vec_env)
    eval_env = make_eval_env(args.env, min(args.eval_envs, args.eval_episodes), args.seed)
    if meta is not None:
        parts: RunParts = restore_run(run_dir, meta, method, env, eval_env, args.buffer_size)
        if args.verbose:
            print(f"Resuming {run_dir.path} at {parts.model.num_timesteps} steps", flush=True)
    else:
        parts = build_run(method, env, args.env, args.seed, defaults.max_episode_steps, args.buffer_size)
    model = parts.model
    formats = ["csv"] + (["tensorboard"] if args.tensorboard else [])
    model.set_logger(make_logger(run_dir.path, formats, None if meta is None else int(meta["timesteps"])))
    eval_cb = parts.eval_callback(
        run_dir,
        eval_env,
        eval_freq=eval_freq,
        n_eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq if args.checkpoint_freq is not None else eval_freq,
        run_config=config,
        verbose=int(args.verbose > 0),
    )
    if isinstance(parts.curriculum, VDSCallback) and args.background_updates != "auto":
        parts.curriculum.background_updates = args.background_updates == "on"
    callbacks: list[BaseCallback] = [eval_cb] if parts.curriculum is None else [parts.curriculum, eval_cb]
    maze = eval_env.envs[0].unwrapped if isinstance(eval_env, DummyVecEnv) else None
    if args.heatmap_freq > 0 and isinstance(maze, MazeEnv):
        callbacks.append(HeatmapCallback(parts.curriculum, maze, run_dir.file(HEATMAPS_DIR), args.heatmap_freq))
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
    save_final_model(run_dir, model, parts.curriculum)
    summary = summarize_run(run_dir, method, args.env, args.seed, model, parts, eval_cb, env, sb3_vds.__version__)
    env.close()
    eval_env.close()
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_vds.train``: exit status 2 and one line for an error (``--debug``: traceback)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = run(args)
    except (ValueError, TypeError, ImportError, FileNotFoundError, NotADirectoryError, PermissionError) as error:
        if args.debug:
            traceback.print_exc()
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    if args.verbose:
        print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
