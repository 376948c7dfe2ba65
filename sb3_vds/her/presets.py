"""One-line configurations: the agent's configurations, the ensemble's presets and per-env defaults.

Agent configurations (:data:`CONFIGS`), for ``Algo(env=env, **her_kwargs(algo, T, config=...))``:

- ``"default"``: the original HER's stabilisers (:mod:`sb3_vds.her.policies`) and sizes, with a Polyak
  ``tau = 0.05`` per gradient step (SB3's convention; SB3's own default is 0.005). It is the benchmarks' DDPG+HER
  baseline: the original's slow target schedule learned several times slower on MazeB (``benchmarks/RESULTS.md``,
  grid ``baseline-mazeb``).
- ``"original-her"``: DDPG+HER exactly as OpenAI baselines ran it for the paper (Appendix D): 3 x 256
  networks, learning rate 1e-3, batch 256, buffer 1e6, gamma = 1 - 1/T, HER 'future' with k = 4, cycles of
  one episode per env followed by 40 gradient steps, Polyak 0.95 once per cycle (SB3:
  ``tau = 1 - 0.95 ** (1 / 40)`` after every step).
- ``"sb3"``: plain SB3 at the same sizes and schedule, none of the stabilisers.
- ``"sb3-her-example"``: the settings of SB3's HER example (its documentation, on highway-env's ``parking-v0``):
  3 x 256 networks, learning rate 1e-3, gamma 0.95, batch 256, buffer 1e6, HER 'future' with k = 4, and SB3's own
  defaults for the rest (one gradient step per env step, tau 0.005, ``learning_starts`` 100).

Ensemble presets (:data:`ENSEMBLE_PRESETS`), for ``VDSCallback(**ENSEMBLE_PRESETS[name])``: ``"default"``
(``VDSCallback``'s own, cheaper, defaults), ``"authors-maze"`` and ``"authors-fetch"`` (the authors' value ensembles
for the mazes and for Fetch/Hand, from their code) and ``"paper"`` (Appendix D's sizes). All of them move the
ensemble's targets by Polyak 0.95 once per training cycle, as the authors' code does.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.rewards import env_return_range
from sb3_vds.her.policies import HerSACPolicy, HerTD3Policy

#: Gradient steps per cycle of the original (n_batches) and its per-cycle Polyak coefficient.
GRADIENT_STEPS_PER_CYCLE = 40
POLYAK_PER_CYCLE = 0.95
#: The per-step tau (SB3's convention) equivalent to one Polyak update of 0.95 per 40-step cycle.
CYCLE_EQUIVALENT_TAU = 1.0 - POLYAK_PER_CYCLE ** (1.0 / GRADIENT_STEPS_PER_CYCLE)

#: The per-step Polyak coefficient (SB3's convention) of the default configuration: on MazeB it learned several times faster
#: than the original's once-per-cycle schedule (``benchmarks/RESULTS.md``, grid ``baseline-mazeb``).
DEFAULT_TAU = 0.05
#: The policy's hidden sizes (actor and critics) in every configuration: the paper's and the original HER's 3 x 256
#: (Appendix D, from the original HER; SB3's HER example uses them too). ``--net-arch`` changes them for a run.
NET_ARCH = (256, 256, 256)

ALGORITHMS = ("ddpg", "td3", "sac", "tqc")
#: The agent's configurations (see the module's docstring); the first is the default.
CONFIGS = ("default", "original-her", "sb3", "sb3-her-example")
#: How training goals are chosen: ``"uniform"`` is the env's own goal distribution (plain HER), ``"vds"`` value
#: disagreement (``VDSCallback``), ``"mega"`` and ``"omega"`` MEGA and OMEGA (``MEGACallback``, Pitis et al. 2020).
CURRICULA = ("uniform", "vds", "mega", "omega")

#: ``VDSCallback``'s own ensemble settings (checked against its signature by the tests), with N = 1000 candidates.
ENSEMBLE_DEFAULTS: dict[str, Any] = {
    "ensemble_size": 3,
    "n_candidates": 1000,
    "disagreement": "std",
    "hidden_sizes": (64, 64),
    "batch_size": 256,
    "updates_per_step": 0.5,
    "target_update": "cycle",
    "init": "xavier",
    "normalizer": "own",
    "actor_precision": "auto",
    "member_precision": "float32",
}

#: MEGACallback's settings that a method name and the CLI spell (``MEGACallback``'s defaults; a ``goal_filter`` by
#: name only, a callable one and ``goal_map`` are given in Python).
MEGA_DEFAULTS: dict[str, Any] = {
    "n_candidates": 100,
    "bandwidth": 0.1,
    "density_samples": 10_000,
    "refit_every": 1,
    "omega_refit_every": 100,
    "step_reward": None,
    "goal_filter": "none",
}

#: The authors' value ensemble for the mazes (https://github.com/zzyunzhi/vds,
#: ``baselines/her/experiment/vds_config.py``): 3 members of the critic's 3 x 256, 256 transitions per member, as many
#: ensemble updates per cycle as policy updates (40 of 40), Adam 1e-3, Polyak 0.95 once per cycle, Xavier
#: initialisation, its own normaliser. ``VDSCallback(**AUTHORS_MAZE_ENSEMBLE_KWARGS)``.
AUTHORS_MAZE_ENSEMBLE_KWARGS: dict[str, Any] = {
    "ensemble_size": 3,
    "n_candidates": 1000,
    "hidden_sizes": (256, 256, 256),
    "batch_size": 256,
    "updates_per_step": 1.0,
    "learning_rate": 1e-3,
    "tau": 0.05,
    "target_update": "cycle",
    "init": "xavier",
    "normalizer": "own",
}

#: The authors' value ensemble for Fetch and Hand (``baselines/her/experiment/config.py`` of the same repository,
#: the command of its README): as for the mazes, with 1000 transitions per member and 100 ensemble updates per 40-update cycle.
AUTHORS_FETCH_ENSEMBLE_KWARGS: dict[str, Any] = {
    **AUTHORS_MAZE_ENSEMBLE_KWARGS,
    "batch_size": 1000,
    "updates_per_step": 2.5,
}

#: Appendix D's sizes: the critic's 3 x 256 and "batch size 1000" per member, one ensemble update per policy update.
PAPER_ENSEMBLE_KWARGS: dict[str, Any] = {**AUTHORS_MAZE_ENSEMBLE_KWARGS, "batch_size": 1000}

#: Named ensembles for ``VDSCallback(**ENSEMBLE_PRESETS[name])`` (``--ensemble-preset`` in the CLI).
ENSEMBLE_PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "authors-maze": AUTHORS_MAZE_ENSEMBLE_KWARGS,
    "authors-fetch": AUTHORS_FETCH_ENSEMBLE_KWARGS,
    "paper": PAPER_ENSEMBLE_KWARGS,
}


@dataclasses.dataclass(frozen=True)
class EnvDefaults:
    """Per-env defaults of the CLI, the zoo conf and the examples (budgets sized for the paper's figures).

    :param timesteps: default budget in env steps
    :param max_episode_steps: T, the episode length
    :param eval_freq: env steps between evaluations
    """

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


def ensure_env_registered(env_id: str) -> None:
    """Register gymnasium-robotics' envs when one of its ids is asked for (sb3_vds's mazes already are).

    :param env_id: a gymnasium id
    """
    if env_id not in gym.registry:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
    if env_id not in gym.registry:
        raise ValueError(
            f"Unknown env {env_id!r}: register it first (import its package), or use one of {sorted(ENV_DEFAULTS)}."
        )


def env_defaults(env_id: str, max_episode_steps: int | None = None) -> EnvDefaults:
    """The defaults of ``env_id``: :data:`ENV_DEFAULTS`' entry, else 100k steps and the spec's time limit.

    :param env_id: a registered gymnasium id
    :param max_episode_steps: T, the time limit the run gives the env (``gym.make(env_id, max_episode_steps=T)``)
        in place of its own; None: the env's
    :return: the defaults
    """
    if max_episode_steps is not None:
        defaults = ENV_DEFAULTS.get(env_id) or EnvDefaults(100_000, max_episode_steps)
        return dataclasses.replace(defaults, max_episode_steps=int(max_episode_steps))
    if env_id in ENV_DEFAULTS:
        return ENV_DEFAULTS[env_id]
    ensure_env_registered(env_id)
    steps = gym.spec(env_id).max_episode_steps
    if steps is None:
        raise ValueError(
            f"{env_id} has no max_episode_steps: goal envs need a time limit. Give it one: --max-episode-steps T for "
            "python -m sb3_vds.train (a gymnasium TimeLimit), --env-kwargs max_episode_steps:T for the zoo, "
            "gym.make(env_id, max_episode_steps=T) in Python, or gym.register(..., max_episode_steps=T)."
        )
    return EnvDefaults(100_000, int(steps))


def config_tau(config: str, algo: str) -> float:
    """The Polyak coefficient (SB3 convention) that configuration ``config`` gives ``algo``.

    :param config: a name of :data:`CONFIGS`
    :param algo: a name of :data:`ALGORITHMS`
    :return: tau
    """
    if config == "original-her":
        # SAC/TQC keep SB3's own tau in the original's preset: the original HER (DDPG) defined no SAC schedule.
        return CYCLE_EQUIVALENT_TAU if algo in ("ddpg", "td3") else 0.005
    if config == "sb3-her-example":
        return 0.005  # SB3's default for its off-policy algorithms
    return DEFAULT_TAU


def paper_n_envs(algo: str) -> int:
    """The paper's number of parallel training envs for ``algo``.

    DDPG/TD3 ran the original HER's 2 envs per cycle; "for SAC-based methods, we run with 1 CPU and a
    single environment" (Appendix D), so SAC and TQC get 1.

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :return: the ``n_envs`` of ``make_vec_env``
    """
    algo = algo.lower()
    algorithm_class(algo)
    return 2 if algo in ("ddpg", "td3") else 1


def algorithm_class(algo: str) -> type[OffPolicyAlgorithm]:
    """The SB3 (or sb3-contrib) class of ``algo`` in :data:`ALGORITHMS`."""
    algo = algo.lower()
    if algo == "tqc":
        try:
            from sb3_contrib import TQC
        except ImportError as error:
            raise ImportError("TQC needs sb3-contrib: pip install 'sb3_vds[contrib]'.") from error
        return TQC
    classes: dict[str, type[OffPolicyAlgorithm]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"Unsupported algorithm {algo!r}: VDS supports {list(ALGORITHMS)}.")
    return classes[algo]


def _her_buffer(her: bool) -> dict[str, Any]:
    if not her:
        return {}
    return {
        "replay_buffer_class": HerReplayBuffer,
        "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"},
    }


def _check_episode_steps(max_episode_steps: int) -> None:
    if max_episode_steps < 2:
        raise ValueError(
            f"max_episode_steps={max_episode_steps}: gamma = 1 - 1/T needs an episode length T of at least 2 "
            "(pass the env's time limit, e.g. 50 for the mazes and Fetch)."
        )


def _env_episodes(env: gym.Env | VecEnv | None, max_episode_steps: int | None) -> tuple[int, int]:
    """T and the number of parallel envs: the env's time limit and ``num_envs``, or 50 and 1 without an env."""
    if env is None:
        return (50 if max_episode_steps is None else max_episode_steps), 1
    spec = env.get_attr("spec", indices=[0])[0] if isinstance(env, VecEnv) else env.spec
    limit = getattr(spec, "max_episode_steps", None)
    if max_episode_steps is None:
        if limit is None:
            raise ValueError("The env has no time limit (spec.max_episode_steps): pass max_episode_steps=T.")
        max_episode_steps = int(limit)
    elif limit is not None and int(limit) != max_episode_steps:
        raise ValueError(
            f"max_episode_steps={max_episode_steps}, but the env's episodes last {limit} steps: pass "
            f"max_episode_steps={limit} (or leave it out to take the env's)."
        )
    return max_episode_steps, (env.num_envs if isinstance(env, VecEnv) else 1)


#: What the policy's target clip needs of the rewards, and the fix in the call that asked for it.
_POLICY_CLIP_NEEDS = (
    "the policy's clipped target range would be wrong",
    "Turn the policy's target clipping off (her_kwargs(..., clip_return=False), on the command line --clip-return "
    "false; for VDS's ensemble too: VDSCallback(clip_return=False))",
)


def her_kwargs(
    algo: str = "ddpg",
    max_episode_steps: int | None = None,
    her: bool = True,
    config: str = "default",
    n_actions: int | None = None,
    env: gym.Env | VecEnv | None = None,
    clip_return: bool = True,
) -> dict[str, Any]:
    """Constructor arguments of configuration ``config`` for ``algo`` (see :data:`CONFIGS`).

    ``DDPG(env=env, seed=0, **her_kwargs("ddpg", max_episode_steps=50))`` is the default: the original
    HER's stabilisers and sizes with ``tau = 0.05`` per gradient step (SB3's convention).

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param max_episode_steps: T, the episode length (gamma = 1 - 1/T; one cycle is T steps per env)
    :param her: use ``HerReplayBuffer`` (else SB3's plain ``DictReplayBuffer``: the "no HER" ablation)
    :param config: ``"default"``, ``"original-her"``, ``"sb3"`` or ``"sb3-her-example"``
    :param n_actions: the action dimension (``"sb3"`` only: DDPG/TD3's Gaussian action noise; default: ``env``'s)
    :param env: the training env: T, the target clip and ``learning_starts`` follow it (see :func:`her_original_kwargs`)
    :param clip_return: clip the policy's TD targets to the sparse rewards' return range (the original HER's
        stabiliser); False for dense rewards (``return_range=None``; the ``"sb3"`` configuration never clips)
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    if config == "sb3-her-example":
        return sb3_her_example_kwargs(algo, her=her)
    if config == "sb3":
        if n_actions is None and env is not None:
            n_actions = int(np.prod(env.action_space.shape or ()))
        if n_actions is None and algo in ("ddpg", "td3"):
            raise ValueError("her_kwargs(config='sb3') needs n_actions (the action dimension) or env= for the action noise.")
        return sb3_plain_kwargs(algo, max_episode_steps, her=her, n_actions=n_actions or 1, env=env)
    if config not in CONFIGS:
        raise ValueError(f"Unknown configuration {config!r}: use one of {list(CONFIGS)}.")
    kwargs = her_original_kwargs(algo, max_episode_steps, her=her, env=env, clip_return=clip_return)
    if config == "default":
        kwargs["tau"] = DEFAULT_TAU
    return kwargs


def her_original_kwargs(
    algo: str = "ddpg",
    max_episode_steps: int | None = None,
    her: bool = True,
    env: gym.Env | VecEnv | None = None,
    clip_return: bool = True,
) -> dict[str, Any]:
    """Constructor arguments of the original HER's exact configuration for ``algo`` (``"original-her"``).

    DDPG/TD3 get every stabiliser (normalisation, action L2 1.0, clipped targets, epsilon-random plus
    Gaussian exploration); SAC/TQC get normalisation and clipped targets (their exploration is their own),
    with the paper's SAC sizes (learning rate 1e-3, buffer 2e6, batch 1000).

    Given the training ``env``, the settings follow it: T is its time limit, the targets are clipped to its
    rewards' return range (``(0, 1/(1-gamma))`` for the 0/1 rewards of PointMaze/AntMaze, see
    :func:`sb3_vds.common.rewards.reward_convention`; other than -1/0 or 0/1 sparse rewards are refused) and
    ``learning_starts`` covers one full episode per env (T x ``num_envs``).

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param max_episode_steps: T, the episode length (gamma = 1 - 1/T; one cycle is T steps per env); default:
        the env's time limit, or 50 without an env
    :param her: use ``HerReplayBuffer`` (else SB3's plain ``DictReplayBuffer``: the "no HER" ablation)
    :param env: the training env (a goal env or vec env); None: -1/0 rewards, ``learning_starts=T``
    :param clip_return: clip TD targets (``return_range``); False for dense rewards: no clip
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    algo = algo.lower()
    algorithm_class(algo)
    max_episode_steps, n_envs = _env_episodes(env, max_episode_steps)
    _check_episode_steps(max_episode_steps)
    gamma = 1.0 - 1.0 / max_episode_steps
    clip: tuple[float, float] | None = None
    if clip_return:
        clip = (-1.0 / (1.0 - gamma), 0.0) if env is None else env_return_range(env, gamma, _POLICY_CLIP_NEEDS)
    common: dict[str, Any] = {
        "learning_rate": 1e-3,
        "gamma": gamma,
        # One cycle: one episode per env (T vec-env steps), then 40 gradient steps.
        "train_freq": (max_episode_steps, "step"),
        "gradient_steps": GRADIENT_STEPS_PER_CYCLE,
        # HER samples only finished episodes; the first cycle fills the buffer. SB3 acts uniformly at random
        # before learning_starts, where the original explored eps-greedily from the first step: the first
        # T / n_envs steps of each env's first episode (25 of 50 with 2 envs) differ. Given the env: a whole
        # episode per env, so that HER never samples before the first episodes end, whatever train_freq.
        "learning_starts": max_episode_steps * n_envs,
        **_her_buffer(her),
    }
    if algo in ("ddpg", "td3"):
        policy_kwargs = {
            "net_arch": list(NET_ARCH),
            "normalize": True,
            "action_l2": 1.0,
            "return_range": clip,
            "exploration_eps": 0.3,
            "exploration_sigma": 0.2,
        }
        return {
            "policy": HerTD3Policy,
            "policy_kwargs": policy_kwargs,
            "buffer_size": 1_000_000,
            "batch_size": 256,
            "tau": CYCLE_EQUIVALENT_TAU,
            **common,
        }
    policy: Any = HerSACPolicy
    if algo == "tqc":
        from sb3_vds.her.contrib import HerTQCPolicy

        policy = HerTQCPolicy
    return {
        "policy": policy,
        "policy_kwargs": {"net_arch": list(NET_ARCH), "normalize": True, "return_range": clip},
        "buffer_size": 2_000_000,
        "batch_size": 1000,
        **common,
    }


def check_config_algo(config: str, algo: str) -> None:
    """Refuse a configuration that cannot train ``algo``: SB3's HER example (``"sb3-her-example"``) is SAC's, with no
    action noise, so DDPG's and TD3's deterministic policies would never explore.

    :param config: a name of :data:`CONFIGS`
    :param algo: a name of :data:`ALGORITHMS`
    """
    if config == "sb3-her-example" and algo.lower() in ("ddpg", "td3"):
        raise ValueError(
            f"config 'sb3-her-example' is SB3's SAC example: it has no action noise, so {algo.upper()}'s deterministic "
            "policy would not explore. Use algo 'sac' or 'tqc' (--algo sac), or config 'sb3' (plain SB3 with Gaussian "
            "action noise)."
        )


def sb3_her_example_kwargs(algo: str = "sac", her: bool = True) -> dict[str, Any]:
    """The settings of SB3's HER example (``"sb3-her-example"``): SB3's documentation trains SAC+HER on highway-env's
    ``parking-v0`` with them; SB3's own defaults for everything they leave out.

    :param algo: ``"sac"`` or ``"tqc"``: the example's SAC explores through its stochastic policy, and the
        settings have no action noise, so DDPG and TD3 (deterministic) are refused
    :param her: use ``HerReplayBuffer`` with k = 4 'future' goals
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    algorithm_class(algo.lower())
    check_config_algo("sb3-her-example", algo)
    kwargs: dict[str, Any] = {
        "policy": "MultiInputPolicy",
        "policy_kwargs": {"net_arch": list(NET_ARCH)},
        "learning_rate": 1e-3,
        "gamma": 0.95,
        "buffer_size": 1_000_000,
        "batch_size": 256,
        **_her_buffer(her),
    }
    return kwargs


def sb3_plain_kwargs(
    algo: str = "ddpg",
    max_episode_steps: int | None = None,
    her: bool = True,
    n_actions: int = 2,
    env: gym.Env | VecEnv | None = None,
) -> dict[str, Any]:
    """Plain SB3 with the paper's sizes and schedule but none of the original's stabilisers (``"sb3"``).

    ``MultiInputPolicy`` 3 x 256, batch 256,
    40 gradient steps per cycle, Gaussian action noise 0.2 (DDPG/TD3), tau 0.05 per gradient step.

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param max_episode_steps: T
    :param her: use ``HerReplayBuffer``
    :param n_actions: action dimension (for the Gaussian noise of DDPG/TD3)
    :param env: the training env: T from its time limit, ``learning_starts`` one episode per env (as
        :func:`her_original_kwargs`)
    :return: keyword arguments for ``Algo(env=env, **kwargs)``, including ``policy``
    """
    algo = algo.lower()
    algorithm_class(algo)
    max_episode_steps, n_envs = _env_episodes(env, max_episode_steps)
    _check_episode_steps(max_episode_steps)
    kwargs: dict[str, Any] = {
        "policy": "MultiInputPolicy",
        "policy_kwargs": {"net_arch": list(NET_ARCH)},
        "learning_rate": 1e-3,
        "gamma": 1.0 - 1.0 / max_episode_steps,
        "buffer_size": 1_000_000,
        "batch_size": 256,
        "tau": 0.05,
        "train_freq": (max_episode_steps, "step"),
        "gradient_steps": GRADIENT_STEPS_PER_CYCLE,
        "learning_starts": max_episode_steps * n_envs,
        **_her_buffer(her),
    }
    if algo in ("ddpg", "td3"):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), 0.2 * np.ones(n_actions))
    return kwargs
