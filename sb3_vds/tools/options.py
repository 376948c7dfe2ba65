"""The options of ``python -m sb3_vds.train``: its parser, their completion (from a checkpoint on ``--resume``,
else the defaults), the checks of their values and the :class:`~sb3_vds.tools.naming.Method` they train."""

from __future__ import annotations

import argparse
import sys
import warnings
from typing import Any

from sb3_vds.curricula.mega.replay_goals import GOAL_FILTERS
from sb3_vds.curricula.registry import curriculum_names
from sb3_vds.curricula.vds.curriculum import DISAGREEMENT_FUNCTIONS
from sb3_vds.curricula.vds.ensemble import ACTOR_PRECISIONS, MEMBER_INITS, MEMBER_PRECISIONS, NORMALIZERS, TARGET_UPDATES
from sb3_vds.curricula.vds.worker import can_fork
from sb3_vds.her.presets import ALGORITHMS, CONFIGS, ENSEMBLE_PRESETS, NET_ARCH, check_config_algo, paper_n_envs
from sb3_vds.tools.arguments import (
    CommandLineParser,
    DeprecatedAlias,
    feature_switch,
    non_negative_int,
    positive_int,
    true_or_false,
)
from sb3_vds.tools.naming import ENSEMBLE_OPTIONS, MEGA_CURRICULA, MEGA_OPTIONS, Method

#: The CLI's one-line description (its ``--help``).
DESCRIPTION = "Train DDPG/TD3/SAC/TQC with HER and a goal curriculum (VDS, MEGA, OMEGA) on a goal env."


class UsageError(ValueError):
    """Arguments that cannot train the run asked for; the message names the option to change."""


#: Option values that checkpoints of sb3_vds 0.4 recorded under other names: ``--config paper`` was the original HER.
_OLD_CONFIG_NAMES = {"paper": "original-her"}
#: Options that runs of sb3_vds 0.5 recorded (``run.json``, ``meta.json``) under another name.
_OLD_OPTION_KEYS = {
    "ensemble_hidden": "ensemble_hidden_sizes",
    "ensemble_batch": "ensemble_batch_size",
    "actor_precision": "ensemble_actor_precision",
}


def build_parser() -> argparse.ArgumentParser:
    """The CLI's arguments (``None`` defaults are filled in by :func:`complete_args`)."""
    parser = CommandLineParser(prog="python -m sb3_vds.train", description=DESCRIPTION)
    parser.add_argument(
        "--env", default=None, help="any registered goal env id (sb3_vds's mazes, Fetch, Hand, ...); default MazeA-v0"
    )
    parser.add_argument("--gym-packages", nargs="+", default=[], metavar="MODULE", help="modules to import that register envs")
    parser.add_argument("--algo", default=None, choices=ALGORITHMS, help="default: ddpg")
    parser.add_argument(
        "--curriculum",
        default=None,
        metavar="NAME",
        help="vds (default), uniform (plain HER), mega or omega (MEGA/OMEGA, Pitis et al. 2020), or one registered "
        "by a module of --gym-packages (sb3_vds.curricula.registry)",
    )
    parser.add_argument("--no-her", action="store_const", const=True, default=None, help="DictReplayBuffer, no relabelling")
    parser.add_argument(
        "--config",
        default=None,
        choices=CONFIGS,
        help="default: the benchmarks' baseline (the original HER's stabilisers, tau 0.05); original-her: its exact "
        "settings; sb3: plain SB3; sb3-her-example: SB3's HER example (parking-v0)",
    )
    parser.add_argument(
        "--timesteps",
        type=positive_int,
        default=None,
        help="env steps (default: per env, presets.ENV_DEFAULTS; a resume: the run's, or a new budget to train to)",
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
    parser.add_argument(
        "--ensemble-preset",
        default=None,
        choices=presets,
        help="authors-maze / authors-fetch: the authors' value ensembles for the mazes / Fetch and Hand; paper: Appendix "
        "D's sizes",
    )
    parser.add_argument("--ensemble-size", type=positive_int, default=None)
    parser.add_argument("--n-candidates", type=positive_int, default=None)
    parser.add_argument("--disagreement", default=None, choices=sorted(DISAGREEMENT_FUNCTIONS))
    parser.add_argument("--ensemble-hidden-sizes", type=positive_int, nargs="+", default=None, help="hidden sizes, e.g. 64 64")
    parser.add_argument("--ensemble-batch-size", type=positive_int, default=None, help="transitions per member and update")
    parser.add_argument("--ensemble-updates-per-step", type=float, default=None)
    parser.add_argument(
        "--ensemble-target-update",
        default=None,
        choices=TARGET_UPDATES,
        help="cycle (default, the authors'): Polyak 0.95 once per training cycle; update: after every ensemble update",
    )
    parser.add_argument("--ensemble-init", default=None, choices=MEMBER_INITS, help="xavier (default, the authors') or torch")
    parser.add_argument(
        "--ensemble-normalizer",
        default=None,
        choices=NORMALIZERS,
        help="own (default, the authors'): the ensemble's own statistics of real transitions; policy: the actor's",
    )
    parser.add_argument(
        "--ensemble-actor-precision", default=None, choices=ACTOR_PRECISIONS, help="the actor's passes for the ensemble"
    )
    parser.add_argument(
        "--ensemble-member-precision",
        default=None,
        choices=MEMBER_PRECISIONS,
        help="float32 (default, the authors'); bfloat16: the members' hidden layers in training",
    )
    # 0.5's spellings, until 0.7.
    for old, new, extra in (
        ("--ensemble-hidden", "--ensemble-hidden-sizes", {"type": positive_int, "nargs": "+"}),
        ("--ensemble-batch", "--ensemble-batch-size", {"type": positive_int}),
        ("--actor-precision", "--ensemble-actor-precision", {"choices": ACTOR_PRECISIONS}),
    ):
        parser.add_argument(old, dest=new[2:].replace("-", "_"), action=DeprecatedAlias, new=new, **extra)  # type: ignore[arg-type]
    parser.add_argument(
        "--background-updates",
        default="auto",
        choices=("auto", "on", "off"),
        help="VDS: the ensemble's updates in a process beside the policy's training (same numbers); auto: on a spare core",
    )
    mega = parser.add_argument_group("MEGA/OMEGA (Pitis et al. 2020; --n-candidates is their N too)")
    mega.add_argument("--bandwidth", type=float, default=None, help="the density's kernel bandwidth, z-scored (0.1)")
    mega.add_argument("--density-samples", type=positive_int, default=None, help="achieved goals per density fit (10000)")
    mega.add_argument("--refit-every", type=positive_int, default=None, help="gradient steps between density refits (1)")
    mega.add_argument("--omega-refit-every", type=positive_int, default=None, help="OMEGA: steps between fits of alpha (100)")
    mega.add_argument(
        "--step-reward",
        type=float,
        default=None,
        help="dense rewards: the reward of a step that misses the goal (negative), the cutoff's unit",
    )
    mega.add_argument(
        "--goal-filter",
        choices=list(GOAL_FILTERS),
        default=None,
        help="which achieved goals may be goals: none (the goal space's bounds, default) or goal-box (inside the box "
        "of the env's own goals: Fetch's block on the table)",
    )
    parser.add_argument(
        "--clip-return",
        type=true_or_false,
        default=None,
        metavar="{true,false}",
        help="clip TD targets (the policy's, VDS's ensemble's) to the sparse rewards' return range (default true); "
        "false for dense rewards (return_range=None, VDSCallback(clip_return=False))",
    )
    parser.add_argument(
        "--max-episode-steps",
        type=positive_int,
        default=None,
        help="T: a time limit for envs without one (a gymnasium TimeLimit; replaces the env's own)",
    )
    parser.add_argument("--heatmap-freq", type=non_negative_int, default=0, help="mazes: env steps between goal heatmaps")
    parser.add_argument("--tau", type=float, default=None, help="override the configuration's Polyak tau (SB3 convention)")
    parser.add_argument(
        "--net-arch",
        type=positive_int,
        nargs="+",
        default=None,
        metavar="SIZE",
        help="the policy's hidden sizes, actor and critics (SB3's net_arch), e.g. 64 64; default: the configuration's "
        + " ".join(map(str, NET_ARCH)),
    )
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
_MEGA_ARGS = tuple((option[2:].replace("-", "_"), name) for name, _, option in MEGA_OPTIONS)
#: The MEGA options VDS has no use for (N is both's).
_MEGA_ONLY_ARGS = tuple(arg for arg, _ in _MEGA_ARGS if arg not in dict(_ENSEMBLE_ARGS))
#: What a run trains, filled in from the checkpoint on ``--resume`` when left out, refused when it differs.
RUN_DEFINING_OPTIONS = (
    *("env", "algo", "curriculum", "no_her", "config", "seed", "tau", "net_arch", "ensemble_preset", "n_envs"),
    *("eval_episodes", "eval_envs", "max_episode_steps", "clip_return"),
    *(arg for arg, _ in _ENSEMBLE_ARGS),
    *_MEGA_ONLY_ARGS,
)
_NEW_RUN_DEFAULTS: dict[str, Any] = {
    "env": "MazeA-v0",
    "algo": "ddpg",
    "curriculum": "vds",
    "no_her": False,
    "config": "default",
    "seed": 0,
    "ensemble_preset": "default",
    # Every evaluation row of a run averages the same number of episodes, so a resume keeps the run's.
    "eval_episodes": 100,
    "eval_envs": 10,
    "clip_return": True,
}


#: Options that, left out, take the configuration's or the ensemble preset's value: spelled out at that value
#: (``--tau 0.05``, ``--ensemble-size 3``) they train the same method, so a resume accepts them.
_METHOD_SETTINGS = ("tau", "net_arch", *(arg for arg, _ in _ENSEMBLE_ARGS), *_MEGA_ONLY_ARGS)


def _same_method(saved: dict[str, Any], name: str, value: Any) -> bool:
    """Whether the checkpoint's recorded options with ``name`` set to ``value`` train the method they trained."""
    if name not in _METHOD_SETTINGS:
        return False
    recorded = argparse.Namespace(**{**_NEW_RUN_DEFAULTS, **dict.fromkeys(_METHOD_SETTINGS), **saved})
    try:
        before = method_from_args(recorded)
        setattr(recorded, name, value)
        return method_from_args(recorded) == before
    except ValueError:  # a setting this run's method has no place for (UsageError is one)
        return False


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _spell(name: str, value: Any) -> str:
    """How an option's value reads on the command line (``--no-her``, ``--ensemble-hidden-sizes 64 64``)."""
    if isinstance(value, bool):
        return _flag(name) if value else f"no {_flag(name)}"
    if isinstance(value, (list, tuple)):
        return f"{_flag(name)} {' '.join(str(item) for item in value)}"
    return f"{_flag(name)} {value}" if value is not None else f"no {_flag(name)}"


def complete_args(args: argparse.Namespace, saved: dict[str, Any] | None) -> None:
    """Fill in the options left out: from the checkpoint's configuration on resume, else the defaults.

    A given run-defining option that differs from the checkpoint's raises a :class:`UsageError`, unless it spells
    out the value the run took by default (``--ensemble-size 3`` for a run that left it out).

    :param args: the parsed arguments (completed in place)
    :param saved: the checkpoint's recorded arguments when resuming, else None
    """
    for old, new in vars(args).pop("deprecated_names", ()):  # warned once, and not recorded in run.json
        warnings.warn(f"{old} is deprecated (removed in 0.7): use {new}", DeprecationWarning, stacklevel=2)
    if saved is not None:
        saved = dict(saved)
        saved.setdefault("curriculum", saved.get("sampler"))  # checkpoints of sb3_vds < 0.5
        saved["config"] = _OLD_CONFIG_NAMES.get(saved.get("config"), saved.get("config"))  # type: ignore[arg-type]
        saved.setdefault("net_arch", None)  # checkpoints of sb3_vds < 0.6: the configuration's sizes
        for name in RUN_DEFINING_OPTIONS:
            value = getattr(args, name)
            # argparse and meta.json both give lists for --ensemble-hidden-sizes, so == compares those too.
            if value is not None and name in saved and value != saved[name]:
                if _same_method(saved, name, value):
                    setattr(args, name, saved[name])  # a default spelled out: the run's own spelling (its method name)
                    continue
                raise UsageError(
                    f"--resume: {_spell(name, value)} differs from the checkpoint in {args.log_dir}, trained with "
                    f"{_spell(name, saved[name])}: pass that to continue the run, or train a new one in another --log-dir."
                )
            if value is None and name in saved:
                setattr(args, name, saved[name])
        # The run's budget and schedules unless changed now (a larger budget trains a finished run on).
        for name in ("timesteps", "eval_freq", "checkpoint_freq"):
            if getattr(args, name) is None and saved.get(name) is not None:
                setattr(args, name, saved[name])
    for name, default in _NEW_RUN_DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    if args.n_envs is None:
        args.n_envs = paper_n_envs(args.algo)


def check_recorded_options(config: Any, path: str, parser: argparse.ArgumentParser | None = None) -> dict[str, Any]:
    """Refuse a recorded configuration (``run.json``, a checkpoint's ``meta.json``) whose options do not have the
    types the CLI gives them, naming the file and the key, before a resume acts on it.

    :param config: the parsed configuration
    :param path: its file, for the message
    :param parser: the CLI's parser (default: :func:`build_parser`)
    :return: the configuration
    """
    if not isinstance(config, dict):
        raise UsageError(f"{path}: a run configuration is a JSON object, got {type(config).__name__}: {_REPAIR}")
    config = dict(config)
    for old, new in _OLD_OPTION_KEYS.items():
        if old in config:
            if new in config and config[new] != config[old]:
                raise UsageError(f"{path}: it records both {old!r} and {new!r} (one is the other's old name): {_REPAIR}")
            config[new] = config.pop(old)
    for action in (parser or build_parser())._actions:
        value = config.get(action.dest)
        if value is None or action.dest == "help":
            continue
        kind = _option_type(action)
        items = value if action.nargs in ("+", "*") and isinstance(value, list) else [value]
        if action.nargs in ("+", "*") and not isinstance(value, list):
            raise UsageError(f"{path}: its {action.dest!r} is {value!r}, not a list: {_REPAIR}")
        for item in items:
            wrong = not isinstance(item, kind) or (isinstance(item, bool) and kind is not bool)
            if wrong or (action.choices is not None and item not in action.choices and action.dest != "config"):
                expected = (
                    f"one of {sorted(map(str, action.choices))}" if action.choices else _KIND_NAMES.get(kind, "a string")
                )
                raise UsageError(f"{path}: its {action.dest!r} is {value!r}, not {expected}: {_REPAIR}")
    return config


_REPAIR = "the file was edited or damaged; restore it, or pass --overwrite to start the run again"


_KIND_NAMES: dict[Any, str] = {bool: "true or false", int: "an integer", (int, float): "a number"}


def _option_type(action: argparse.Action) -> Any:
    if action.nargs == 0 or isinstance(action.default, bool) or action.type is true_or_false:
        return bool
    if action.type is float:
        return (int, float)  # JSON writes 1.0 as 1.0, a user may write 1
    if action.type is not None and action.type is not str:
        return int
    return str


def method_from_args(args: argparse.Namespace) -> Method:
    """The :class:`~sb3_vds.tools.naming.Method` that the (completed) arguments train."""
    ensemble = tuple((name, getattr(args, arg)) for arg, name in _ENSEMBLE_ARGS if getattr(args, arg) is not None)
    if args.curriculum not in curriculum_names():
        raise UsageError(
            f"--curriculum {args.curriculum}: unknown curriculum; use one of {', '.join(curriculum_names())}, or name the "
            "module that registers yours with --gym-packages (sb3_vds.curricula.registry.register_curriculum)."
        )
    mega: tuple[tuple[str, Any], ...] = ()
    if args.curriculum in MEGA_CURRICULA:
        mega = tuple((name, getattr(args, arg)) for arg, name in _MEGA_ARGS if getattr(args, arg, None) is not None)
        ensemble = ()
    if args.curriculum != "vds":
        shared = dict(_MEGA_ARGS) if args.curriculum in MEGA_CURRICULA else {}
        given = [arg for arg, _ in _ENSEMBLE_ARGS if getattr(args, arg) is not None and arg not in shared]
        given += ["ensemble_preset"] if args.ensemble_preset != "default" else []
        if given:
            raise UsageError(
                f"{', '.join(_flag(name) for name in given)}: only --curriculum vds has an ensemble to set, this run is "
                f"--curriculum {args.curriculum}: drop it or use --curriculum vds."
            )
    if args.curriculum not in MEGA_CURRICULA:
        given = [arg for arg in _MEGA_ONLY_ARGS if getattr(args, arg, None) is not None]
        if given:
            raise UsageError(
                f"{', '.join(_flag(name) for name in given)}: only --curriculum mega or omega has these settings, this run "
                f"is --curriculum {args.curriculum}: drop it or use --curriculum mega/omega."
            )
    return Method(
        algo=args.algo,
        her=not args.no_her,
        curriculum=args.curriculum,
        config=args.config,
        tau=args.tau,
        net_arch=None if args.net_arch is None else tuple(args.net_arch),
        ensemble_preset=args.ensemble_preset,
        ensemble=ensemble,
        clip_return=bool(args.clip_return),
        mega=mega,
    )


def check_args(args: argparse.Namespace) -> None:
    """Refuse option values that would fail later, naming the option to change."""
    if args.tau is not None and not 0.0 < args.tau <= 1.0:
        raise UsageError(f"--tau {args.tau}: the Polyak coefficient (SB3 convention) must be in (0, 1].")
    args.progress_bar = feature_switch(args.progress_bar, "--progress-bar", ("tqdm", "rich"))
    args.tensorboard = feature_switch(args.tensorboard, "--tensorboard", ("tensorboard",))
    if args.resume and args.overwrite:
        raise UsageError("--resume continues the run in --log-dir and --overwrite replaces it: pass one of them.")
    if args.ensemble_size is not None and args.ensemble_size < 2 and args.disagreement != "uniform":
        raise UsageError(
            f"--ensemble-size {args.ensemble_size}: a disagreement needs at least 2 members (the paper uses 3); "
            "only --disagreement uniform (the ablation's uniform goals) trains one."
        )
    if args.config is not None and not args.resume:
        algo = args.algo if args.algo is not None else _NEW_RUN_DEFAULTS["algo"]
        try:
            check_config_algo(args.config, algo)
        except ValueError as error:
            raise UsageError(f"--config {args.config} with --algo {algo}: {error}") from None
    if args.background_updates == "on" and not can_fork():
        raise UsageError(
            f"--background-updates on trains the ensemble in a forked worker process, which needs Linux (this is "
            f"{sys.platform}): pass --background-updates auto or off (the updates then run in the training loop)."
        )
    u = args.ensemble_updates_per_step
    if u is not None and not (u >= 0 and u != float("inf")):
        raise UsageError(f"--ensemble-updates-per-step {u}: must be a finite number >= 0 (0.5: every second policy step).")
