"""Reproduce DDPG + HER + VDS (Value Disagreement Sampling) on HandReach-v3 with the paper's settings.

Trains DDPG with hindsight experience replay in the original HER's configuration (2 envs, episode
length T = 50) and the VDS goal curriculum (K = 3 Q-functions, N = 1000 candidates, f = std; the
ensemble's own sizes are VDSCallback's defaults, sb3_vds.PAPER_VDS_KWARGS has the paper's), then
reports success on the env's own uniform goal distribution, from a separate env without curriculum.

Usage: python examples/hand_reach.py [--timesteps N] [--seed S] [--eval-episodes E]
"""

import argparse

from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import VDSCallback, VecGoalCurriculum  # importing sb3_vds registers the mazes, Fetch and Hand envs
from sb3_vds.evaluation import evaluate_success
from sb3_vds.policies import HerTD3Policy
from sb3_vds.train import ENV_DEFAULTS

ENV_ID = "HandReach-v3"
T = 50  # episode length

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=ENV_DEFAULTS[ENV_ID].timesteps)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100)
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
            target_q_clip=(-1 / (1 - gamma), 0),
            exploration_eps=0.3,
            exploration_sigma=0.2,
        ),
        learning_rate=1e-3,
        buffer_size=1_000_000,
        batch_size=256,
        gamma=gamma,
        tau=1 - 0.95 ** (1 / 40),  # the original: 0.95 once per cycle; tau=0.05 learned faster on MazeB (RESULTS.md)
        train_freq=(T, "step"),
        gradient_steps=40,
        learning_starts=T,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        seed=args.seed,
    )
    vds = VDSCallback(ensemble_size=3, n_candidates=1000, disagreement="std")  # sb3_vds: the VDS sampler
    model.learn(args.timesteps, callback=vds)

    eval_env = make_vec_env(ENV_ID, n_envs=5, seed=args.seed + 10_000)  # no curriculum: uniform goals
    result = evaluate_success(model, eval_env, args.eval_episodes)
    print(
        f"{ENV_ID} after {args.timesteps} steps, {args.eval_episodes} episodes on uniform goals: "
        f"success rate {result['success_rate']:.2f}, mean return {result['mean_return']:.1f}"
    )
