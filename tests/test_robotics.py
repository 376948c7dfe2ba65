"""VecGoalCurriculum on the 13 gymnasium-robotics tasks of the paper (Fetch v4, Hand)."""

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import sb3_vds  # noqa: F401  (also registers gymnasium_robotics)
from sb3_vds import CurriculumGoalWrapper, VecGoalCurriculum
from sb3_vds.envs.goal_sources import GoalSource, builtin_goal_map, builtin_proposer, looped_goals
from sb3_vds.her.presets import ENV_DEFAULTS

FETCH = [env_id for env_id in ENV_DEFAULTS if env_id.startswith("Fetch")]
HAND = [env_id for env_id in ENV_DEFAULTS if env_id.startswith("Hand")]


def ks_statistic(a, b):
    """Two-sample Kolmogorov-Smirnov statistic."""
    grid = np.sort(np.concatenate([a, b]))
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / len(a)
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / len(b)
    return np.max(np.abs(cdf_a - cdf_b))


@pytest.mark.parametrize("env_id", FETCH + HAND)
def test_vectorised_candidates_follow_the_envs_own_sample_goal(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    sampler = builtin_proposer(env)
    assert sampler is not looped_goals, "every paper task has a vectorised sampler"
    n = 2000
    state_before = unwrapped.np_random.bit_generator.state
    vectorised = sampler(unwrapped, n, np.random.default_rng(0))
    # The env's own _sample_goal, n times, with a separate generator.
    reference = looped_goals(unwrapped, n, np.random.default_rng(1))
    assert unwrapped.np_random.bit_generator.state == state_before  # the env's stream is untouched
    assert vectorised.shape == reference.shape == (n, unwrapped.goal.shape[0])
    # Same distribution per coordinate: KS statistic below the 0.001 critical value (1.95 * sqrt(2/n)).
    for dim in range(vectorised.shape[1]):
        assert ks_statistic(vectorised[:, dim], reference[:, dim]) < 1.95 * np.sqrt(2 / n), dim
    # Quaternion goals are unit quaternions.
    if vectorised.shape[1] == 7:
        np.testing.assert_allclose(np.linalg.norm(vectorised[:, 3:], axis=1), 1.0, rtol=1e-6)


@pytest.mark.parametrize("env_id", ["FetchReach-v4", "FetchPush-v4", "HandReach-v3", "HandManipulateEgg-v1"])
def test_goal_injection_on_robotics_tasks(env_id):
    env = VecGoalCurriculum(make_vec_env(env_id, n_envs=2, seed=0), n_candidates=32)
    env.seed(0)
    obs = env.reset()
    rng = np.random.default_rng(0)
    T = env.get_attr("spec")[0].max_episode_steps
    resets = 0
    for _ in range(T + 2):
        goal_before = obs["desired_goal"].copy()
        actions = rng.uniform(-1, 1, size=(2, *env.action_space.shape))
        obs, rewards, dones, infos = env.step(actions)
        internal = np.array([e.unwrapped.goal for e in env.venv.envs])
        np.testing.assert_array_equal(internal, obs["desired_goal"])
        for i in range(2):
            if dones[i]:
                resets += 1
                terminal = infos[i]["terminal_observation"]
                np.testing.assert_array_equal(terminal["desired_goal"], goal_before[i])
                achieved = terminal["achieved_goal"]
                goal = goal_before[i]
            else:
                achieved, goal = obs["achieved_goal"][i], obs["desired_goal"][i]
            unwrapped = env.venv.envs[i].unwrapped
            assert rewards[i] == unwrapped.compute_reward(achieved, goal, infos[i])
            assert infos[i]["is_success"] == unwrapped._is_success(achieved, goal)
    assert resets == 2
    assert len(env.chosen_goals) == 4


def test_subproc_robotics_needs_the_gym_wrapper():
    venv = make_vec_env("FetchReach-v4", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv)
    try:
        with pytest.raises(ValueError, match="CurriculumGoalWrapper"):
            VecGoalCurriculum(venv)
    finally:
        venv.close()
    dummy = VecGoalCurriculum(make_vec_env("FetchReach-v4", n_envs=2, seed=0), n_candidates=16)
    wrapped = make_vec_env("FetchReach-v4", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, wrapper_class=CurriculumGoalWrapper)
    subproc = VecGoalCurriculum(wrapped, n_candidates=16)
    try:
        for env in (dummy, subproc):
            env.seed(4)
            env.reset()
            for _ in range(120):
                obs, *_ = env.step(np.zeros((2, 4), dtype=np.float32))
            np.testing.assert_array_equal(np.array(env.get_attr("goal")), obs["desired_goal"])
        # Same seed, same goals in or out of subprocesses.
        np.testing.assert_array_equal(np.array(dummy.chosen_goals), np.array(subproc.chosen_goals))
    finally:
        subproc.close()


def test_user_proposer_for_other_goal_envs():
    calls = []

    def sampler(env, n, rng):
        calls.append(n)
        return np.repeat(env.initial_gripper_xpos[None, :3], n, axis=0) + rng.uniform(-0.01, 0.01, size=(n, 3))

    env = VecGoalCurriculum(make_vec_env("FetchReach-v4", n_envs=1, seed=0), n_candidates=8, proposer=sampler)
    obs = env.reset()
    assert calls == [8]
    start = env.venv.envs[0].unwrapped.initial_gripper_xpos[:3]
    assert np.all(np.abs(obs["desired_goal"][0] - start) <= 0.01)
    with pytest.raises(ValueError, match=r"shape \(n=3"):
        GoalSource(gym.make("FetchReach-v4"), lambda env, n, rng: np.zeros((n + 1, 3))).sample(3, 0)


#: One env of each family whose achieved goals builtin_goal_map leaves as they are (parking's map is
#: test_sb3_goal_envs'): the sb3_vds mazes, gymnasium-robotics' PointMaze, AntMaze, Fetch and Hand (positions and
#: poses with unit quaternions), panda-gym.
IDENTITY_FAMILIES = [
    "MazeB-v0",
    "PointMaze_UMaze-v3",
    "AntMaze_UMaze-v5",
    "FetchPush-v4",
    "HandReach-v3",
    "HandManipulateBlockRotateXYZ-v1",
    "PandaPush-v3",
]


@pytest.mark.parametrize("env_id", IDENTITY_FAMILIES)
def test_an_achieved_goal_is_a_goal_the_env_takes_as_it_is(env_id):
    if env_id.startswith("Panda"):
        import panda_gym  # noqa: F401  (registers the Panda envs; pinned by the tests extra)
    env = gym.make(env_id)
    try:
        assert builtin_goal_map(env) is None
        # An achieved goal of one episode, a few random steps from its start ...
        obs, _ = env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(10):
            obs, *_ = env.step(env.action_space.sample())
        goal = obs["achieved_goal"].copy()
        # ... lies in the goal space and, set as the goal of another episode, is the goal the env shows.
        space = env.observation_space["desired_goal"]
        assert space.contains(goal.astype(space.dtype))
        env.reset(seed=1)
        GoalSource(env).set_goal(goal)
        obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
        np.testing.assert_allclose(obs["desired_goal"], goal, rtol=1e-6, atol=1e-6)
    finally:
        env.close()
