"""DDPG + HER + VDS (Value Disagreement Sampling) on HandManipulateBlock-v1, sb3_vds's default settings.

Trains DDPG with hindsight experience replay in the default configuration (the original HER's stabilisers
and sizes, 2 envs, episode length T = 100, tau = 0.05 per gradient step: the benchmarks' baseline) and, with
``--curriculum vds`` (the default), the VDS goal curriculum (K = 3 Q-functions, N = 1000 candidates,
f = std; the ensemble's own sizes are VDSCallback's defaults, the authors' are the
presets of sb3_vds.her.presets.ENSEMBLE_PRESETS); ``--curriculum uniform`` trains plain HER, ``mega``/``omega``
the MEGA/OMEGA curricula. Then reports success on the env's own uniform goal distribution, from a separate
env without curriculum.

Usage: python examples/hand_manipulate_block.py [--timesteps N] [--seed S] [--eval-episodes E]
       [--curriculum vds|uniform|mega|omega]
"""

import argparse

from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import MEGACallback, VDSCallback, VecGoalCurriculum  # importing sb3_vds registers the mazes, Fetch and Hand envs
from sb3_vds.common.evaluation import evaluate_success
from sb3_vds.her.policies import HerTD3Policy
from sb3_vds.her.presets import CURRICULA, ENV_DEFAULTS

ENV_ID = "HandManipulateBlock-v1"
T = 100  # episode length

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=ENV_DEFAULTS[ENV_ID].timesteps)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--curriculum", default="vds", choices=CURRICULA, help="vds, uniform (plain HER), mega or omega")
    args = parser.parse_args()

    gamma = 1 - 1 / T
    env = VecGoalCurriculum(make_vec_env(ENV_ID, n_envs=2, seed=args.seed))  # sb3_vds: the goal curriculum
    model = DDPG(
        HerTD3Policy,
        env,
        policy_kwargs=dict(
            net_arch=[256, 256, 256],
            normalize=True,
            action_l2=1.0,
            return_range=(-1 / (1 - gamma), 0),
            exploration_eps=0.3,
            exploration_sigma=0.2,
        ),
        learning_rate=1e-3,
        buffer_size=1_000_000,
        batch_size=256,
        gamma=gamma,
        tau=0.05,  # per step; the original's 0.95 once per cycle learned several times slower on MazeB (RESULTS.md)
        train_freq=(T, "step"),
        gradient_steps=40,
        learning_starts=T,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        seed=args.seed,
    )
    callback: BaseCallback | None = None
    if args.curriculum == "vds":
        callback = VDSCallback(ensemble_size=3, n_candidates=1000, disagreement="std")  # sb3_vds: the VDS curriculum
    elif args.curriculum in ("mega", "omega"):
        callback = MEGACallback(omega=args.curriculum == "omega")  # sb3_vds: MEGA/OMEGA (Pitis et al. 2020)
    model.learn(args.timesteps, callback=callback)

    eval_env = make_vec_env(ENV_ID, n_envs=5, seed=10_000 + 5 * args.seed)  # no curriculum: uniform goals; 5 envs per seed
    result = evaluate_success(model, eval_env, args.eval_episodes)
    print(
        f"{ENV_ID} ({args.curriculum}) after {args.timesteps} steps, {args.eval_episodes} episodes on uniform goals: "
        f"success rate {result['success_rate']:.2f}, mean return {result['mean_return']:.1f}"
    )
