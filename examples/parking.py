"""SAC + HER + a goal curriculum on highway-env's parking-v0, with the settings of SB3's HER example.

``pip install 'sb3_vds[parking]'``. parking-v0's spec has no time limit (the env's own ``duration`` ends an episode
after 500 steps, which its spec does not say) and its rewards are dense (minus a weighted distance to the parking
spot), so the env gets a 100-step ``TimeLimit`` (as RL Zoo's parking config has it), VDS's ensemble no target clip
(``clip_return=False``), and MEGA/OMEGA their cutoff in parking's reward scale (``step_reward``). ``--curriculum
uniform`` trains plain HER with SB3's example settings (its episodes cut at 100 steps). Then reports success on the
env's own goal distribution, from a separate env without curriculum.

Usage: python examples/parking.py [--timesteps N] [--seed S] [--eval-episodes E]
       [--curriculum vds|uniform|mega|omega]
"""

import argparse

import gymnasium as gym
import highway_env  # noqa: F401  (registers parking-v0)
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import MEGACallback, VDSCallback, VecGoalCurriculum
from sb3_vds.common.evaluation import evaluate_success
from sb3_vds.her.presets import CURRICULA

ENV_ID = "parking-v0"
T = 100  # episode length (a TimeLimit: the env's spec has none)
#: The reward of a step that misses the spot, in parking's scale (minus the square root of a weighted distance: about
#: -0.3 to -0.5 from the start; success is above -0.12): MEGA/OMEGA's cutoff counts such steps.
STEP_REWARD = -0.5


def make_env() -> gym.Env:
    return gym.make(ENV_ID, max_episode_steps=T)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--curriculum", default="vds", choices=CURRICULA, help="vds, uniform (plain HER), mega or omega")
    args = parser.parse_args()

    env = VecGoalCurriculum(make_vec_env(make_env, n_envs=1, seed=args.seed))  # sb3_vds: the goal curriculum
    # SB3's HER example for parking-v0 (its documentation).
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        buffer_size=1_000_000,
        learning_rate=1e-3,
        gamma=0.95,
        batch_size=256,
        policy_kwargs=dict(net_arch=[256, 256, 256]),
        seed=args.seed,
    )
    callback: BaseCallback | None = None
    if args.curriculum == "vds":
        callback = VDSCallback(clip_return=False)  # sb3_vds: VDS, no target clip for dense rewards
    elif args.curriculum in ("mega", "omega"):
        # sb3_vds: MEGA/OMEGA (Pitis et al. 2020), the cutoff in parking's reward scale
        callback = MEGACallback(omega=args.curriculum == "omega", step_reward=STEP_REWARD)
    model.learn(args.timesteps, callback=callback)

    eval_env = make_vec_env(make_env, n_envs=5, seed=10_000 + 5 * args.seed)  # no curriculum; 5 envs per seed
    result = evaluate_success(model, eval_env, args.eval_episodes)
    print(
        f"{ENV_ID} ({args.curriculum}) after {args.timesteps} steps, {args.eval_episodes} episodes on the env's own goals: "
        f"success rate {result['success_rate']:.2f}, mean return {result['mean_return']:.1f}"
    )
