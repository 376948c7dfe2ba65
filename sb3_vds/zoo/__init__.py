"""RL Baselines3 Zoo configuration: HER + a goal curriculum in the default configuration, from the zoo's command line::

    python -m rl_zoo3.train --algo tqc --env FetchPush-v4 --gym-packages sb3_vds --conf-file sb3_vds.zoo

The curriculum is the conf file's name: ``sb3_vds.zoo`` (or ``sb3_vds.zoo.vds``) for VDS, ``sb3_vds.zoo.uniform``
for plain HER, ``sb3_vds.zoo.mega`` and ``sb3_vds.zoo.omega`` for MEGA and OMEGA; everything else is the same.

``--gym-packages sb3_vds`` registers the mazes and gymnasium-robotics' Fetch ``-v4`` and Hand envs;
``--conf-file sb3_vds.zoo`` makes the zoo read :data:`hyperparams` here, one entry per env of
:data:`sb3_vds.her.presets.ENV_DEFAULTS` and one for the zoo's ``--env`` if it is another registered goal env
(its episode length from its spec): the default configuration (:func:`sb3_vds.her.presets.her_kwargs`, the
benchmarks' DDPG+HER baseline), the paper's number of envs (:func:`sb3_vds.her.presets.paper_n_envs`: 2 for
ddpg/td3, 1 for sac/tqc), the default budget, the training env wrapped in a :class:`~sb3_vds.VecGoalCurriculum`
(``vec_env_wrapper``) driven by the curriculum's callback (``callback``: :class:`~sb3_vds.VDSCallback`,
:class:`~sb3_vds.MEGACallback`, none for uniform goals), and ``is_success`` written
to the monitor files (``monitor_kwargs``; the zoo does so only for old robotics entry points).

The algorithm: the zoo gives a conf module no algorithm (its own configs are one YAML file per algorithm),
yet the paper's settings depend on it (policy class, DDPG/TD3 exploration, buffer and batch sizes, tau).
:data:`hyperparams` is therefore built when the zoo reads it, for the ``--algo`` of the zoo's command line
(ddpg, td3, sac or tqc). A program that drives ``ExperimentManager`` itself passes a module of its own
holding ``hyperparams = sb3_vds.zoo.zoo_hyperparams("tqc")``.

The evaluation env: the zoo wraps its ``EvalCallback`` env in the same ``vec_env_wrapper``.
:func:`goal_curriculum` starts every env with the uniform curriculum and one candidate per episode,
which is the env's own goal distribution; only the curriculum's callback, which attaches to the model's env
(the training env), hands it its own curriculum and N candidates. So the zoo's ``eval/`` success is
measured on uniform goals.

An env without a time limit (highway-env ``parking-v0``) takes one from the zoo's ``--env-kwargs max_episode_steps:T``
(the zoo passes it to ``gym.make``); an env with dense rewards gets no target clip (``return_range=None``,
``VDSCallback(clip_return=False)``). MEGA/OMEGA's cutoff needs the reward of a step that misses the goal on such
an env, which the zoo's command line cannot carry: the conf modules refuse it in one line, and a conf module of
your own passes it (``hyperparams = sb3_vds.zoo.zoo_hyperparams("sac", ["parking-v0"], "omega",
max_episode_steps=100, step_reward=-0.5)``; ``--step-reward`` in the CLI).

Not covered: the zoo's ``model.save`` stores no curriculum state, so ``--trained-agent`` (``-i``) resumes
with a fresh ensemble (and streams re-seeded); ``python -m sb3_vds.train --resume`` restores both.
"""

from __future__ import annotations

import argparse
import copy
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.rewards import reward_convention
from sb3_vds.curricula.wrapper import VecGoalCurriculum
from sb3_vds.her.presets import ALGORITHMS, ENV_DEFAULTS, EnvDefaults, env_defaults, her_kwargs, paper_n_envs

#: The VDS callback of every entry (K, N and f of the paper; the ensemble's other settings: VDSCallback's defaults).
VDS_KWARGS: dict[str, Any] = {"ensemble_size": 3, "n_candidates": 1000, "disagreement": "std"}
#: The callback that chooses each curriculum's goals, as the zoo's ``callback`` entry (uniform goals: none).
CURRICULUM_CALLBACKS: dict[str, list[dict[str, dict[str, Any]]]] = {
    "vds": [{"sb3_vds.VDSCallback": VDS_KWARGS}],
    "mega": [{"sb3_vds.MEGACallback": {}}],
    "omega": [{"sb3_vds.MEGACallback": {"omega": True}}],
    "uniform": [],
}


def goal_curriculum(venv: VecEnv) -> VecGoalCurriculum:
    """The zoo's ``vec_env_wrapper``: a uniform :class:`~sb3_vds.VecGoalCurriculum` with one candidate per episode.

    On the evaluation env it stays so (the env's own goal distribution); on the training env the
    curriculum's callback plugs in its selector and N. The curriculum's generator is seeded from the
    seed the zoo gave ``make_vec_env`` (the model's seed replaces it on the training env), so that
    evaluation goals repeat with ``--seed``.

    :param venv: the vec env the zoo built
    :return: the curriculum-wrapped vec env
    """
    # Seeded from the seed the zoo gave make_vec_env (VecGoalCurriculum's default).
    return VecGoalCurriculum(venv, n_candidates=1)


def _class_path(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def zoo_hyperparams(
    algo: str,
    env_ids: Sequence[str] = (),
    curriculum: str = "vds",
    max_episode_steps: int | None = None,
    step_reward: float | None = None,
) -> dict[str, dict[str, Any]]:
    """The zoo's hyperparameters of ``algo`` for every env of :data:`~sb3_vds.her.presets.ENV_DEFAULTS` and ``env_ids``.

    Classes are given by name (as the zoo's YAML files do), so that the zoo's saved ``config.yml`` stays
    readable; every call builds new dicts (the zoo edits the entry it reads).

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param env_ids: other registered goal envs (their episode length and budget: :func:`~sb3_vds.her.presets.env_defaults`)
    :param curriculum: ``"vds"``, ``"uniform"`` (plain HER), ``"mega"`` or ``"omega"`` (:data:`CURRICULUM_CALLBACKS`)
    :param max_episode_steps: the time limit the zoo gives ``env_ids`` (its ``--env-kwargs max_episode_steps:T``, which
        it passes to ``gym.make``), for envs without one of their own (highway-env ``parking-v0``)
    :param step_reward: MEGA/OMEGA on ``env_ids`` with dense rewards: the env's reward of a step that misses the goal,
        which states their cutoff in the env's own scale (``MEGACallback(step_reward=r)``, the CLI's ``--step-reward``);
        without it such an env is refused
    :return: ``{env_id: hyperparameters}``
    """
    algo = algo.lower()
    if algo not in ALGORITHMS:
        raise ValueError(f"sb3_vds.zoo supports --algo {' | '.join(ALGORITHMS)}, got {algo!r}.")
    if curriculum not in CURRICULUM_CALLBACKS:
        raise ValueError(f"sb3_vds.zoo: unknown curriculum {curriculum!r}: use one of {list(CURRICULUM_CALLBACKS)}.")
    entries: dict[str, dict[str, Any]] = {}
    others = {env_id: env_defaults(env_id, max_episode_steps) for env_id in env_ids if env_id not in ENV_DEFAULTS}
    every = {**ENV_DEFAULTS, **others}
    for env_id, defaults in every.items():
        # Each entry's own callbacks: a dense-reward env's VDSCallback(clip_return=False) is that env's alone.
        callbacks = copy.deepcopy(CURRICULUM_CALLBACKS[curriculum])
        success_key = "is_success"
        if env_id in ENV_DEFAULTS:
            kwargs = her_kwargs(algo, defaults.max_episode_steps)
        else:
            # An env sb3_vds does not ship: a probe of it says its target clip and success key.
            limit: dict[str, Any] = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
            probe = gym.make(env_id, **limit)
            try:
                kwargs, success_key = _probed_entry(probe, env_id, algo, curriculum, defaults, callbacks, step_reward)
            finally:
                probe.close()
        policy = kwargs.pop("policy")
        kwargs.pop("replay_buffer_class")
        entries[env_id] = {
            "n_timesteps": defaults.timesteps,
            # The paper's: 2 for DDPG/TD3, 1 for SAC/TQC (Appendix D).
            "n_envs": paper_n_envs(algo),
            "policy": _class_path(policy),
            # The zoo evaluates this name where SB3's HerReplayBuffer is imported.
            "replay_buffer_class": "HerReplayBuffer",
            **kwargs,
            # Seeded resets where the env reseeds from OS entropy otherwise (panda-gym), then candidate drawing
            # and goal setting inside each env's process, for --vec-env subproc.
            "env_wrapper": ["sb3_vds.envs.seeded_resets.seed_resets_where_needed", "sb3_vds.CurriculumGoalWrapper"],
            "vec_env_wrapper": "sb3_vds.zoo.goal_curriculum",
            "monitor_kwargs": {"info_keywords": (success_key,)},
        }
        if callbacks:
            entries[env_id]["callback"] = callbacks
    return entries


def _probed_entry(
    probe: gym.Env,
    env_id: str,
    algo: str,
    curriculum: str,
    defaults: EnvDefaults,
    callbacks: list[dict[str, dict[str, Any]]],
    step_reward: float | None,
) -> tuple[dict[str, Any], str]:
    """The hyperparameters of an env sb3_vds does not ship, from a probe of it: its reward convention sets the target
    clip (0/1 rewards of PointMaze/AntMaze; none for dense rewards, VDS's too, and MEGA/OMEGA's ``step_reward``), and
    the monitor records the success key it reports (theirs is "success"). ``callbacks`` are edited in place."""
    # Dense rewards (parking) have no return range to clip targets to: the policy's and VDS's clips go.
    clip_return = _sparse_rewards(probe)
    kwargs = her_kwargs(algo, defaults.max_episode_steps, env=probe, clip_return=clip_return)
    if not clip_return:
        for callback in callbacks:
            if "sb3_vds.VDSCallback" in callback:
                callback["sb3_vds.VDSCallback"] = {**callback["sb3_vds.VDSCallback"], "clip_return": False}
            if "sb3_vds.MEGACallback" in callback:
                if step_reward is None:
                    raise ValueError(
                        f"{env_id}'s rewards are dense, and {curriculum.upper()}'s achievability cutoff reads Q as a "
                        "sparse return: the zoo's command line cannot give the reward of a step that misses the goal. "
                        "Use a conf module of your own, hyperparams = "
                        f'sb3_vds.zoo.zoo_hyperparams("{algo}", ["{env_id}"], "{curriculum}", max_episode_steps=T, '
                        "step_reward=r) (the zoo's --env-kwargs max_episode_steps:T still gives the env its limit), "
                        f"or python -m sb3_vds.train --curriculum {curriculum} --step-reward r, or --conf-file "
                        "sb3_vds.zoo (VDS) or sb3_vds.zoo.uniform."
                    )
                callback["sb3_vds.MEGACallback"] = {**callback["sb3_vds.MEGACallback"], "step_reward": step_reward}
    probe.reset(seed=0)
    info = probe.step(probe.action_space.sample())[-1]
    success_key = "success" if "success" in info and "is_success" not in info else "is_success"
    return kwargs, success_key


def _sparse_rewards(env: gym.Env) -> bool:
    try:
        reward_convention(env)
    except ValueError:
        return False
    return True


def command_line_algo(argv: list[str] | None = None) -> str:
    """The ``--algo`` of the zoo's command line (the zoo's default, ``ppo``, when absent).

    :param argv: the arguments (default: ``sys.argv[1:]``)
    :return: the algorithm's name
    """
    return _command_line(argv)[0]


def _command_line(argv: list[str] | None = None) -> tuple[str, str | None, int | None]:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default=None)
    parser.add_argument("--env-kwargs", nargs="+", default=[])
    known, _ = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    # The zoo evaluates each value as Python (StoreDict): an integer here.
    limits = [item.partition(":")[2] for item in known.env_kwargs if item.partition(":")[0] == "max_episode_steps"]
    try:
        limit = int(limits[-1]) if limits else None
    except ValueError:
        raise ValueError(
            f"--env-kwargs max_episode_steps:{limits[-1]}: give the time limit as an integer, e.g. 100."
        ) from None
    return str(known.algo), known.env, limit


def conf_hyperparams(module: str, name: str, curriculum: str) -> dict[str, dict[str, Any]]:
    """A conf module's ``hyperparams``, built on access for the zoo's ``--algo`` and ``--env`` and ``curriculum``.

    ``--conf-file sb3_vds.zoo`` (VDS) and ``sb3_vds.zoo.<curriculum>`` make the zoo read
    ``importlib.import_module(conf_file).hyperparams`` after parsing its command line.

    :param module: the conf module's name (for the error of another attribute)
    :param name: the attribute asked for
    :param curriculum: the module's curriculum
    :return: :func:`zoo_hyperparams` of the command line's algorithm, with its env if sb3_vds does not ship it
    """
    if name != "hyperparams":
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    algo, env_id, max_episode_steps = _command_line()
    if algo.lower() not in ALGORITHMS:
        raise ValueError(
            f"sb3_vds.zoo builds its hyperparameters for the zoo's --algo, which must be one of {list(ALGORITHMS)} "
            f"(got {algo!r}). Outside the zoo's command line, use sb3_vds.zoo.zoo_hyperparams(algo)."
        )
    # The zoo imported its --gym-packages before reading the conf: a goal env of theirs is registered now.
    try:
        return zoo_hyperparams(algo, [env_id] if env_id is not None else [], curriculum, max_episode_steps)
    except ValueError as error:
        # The zoo would bury it in its own traceback: one line, and the zoo stops (exit status 1).
        raise SystemExit(f"sb3_vds.zoo: {error}") from None


def __getattr__(name: str) -> Any:
    return conf_hyperparams(__name__, name, "vds")
