"""Any goal env through VecGoalCurriculum: sb3_vds mazes, gymnasium-robotics Point/AntMaze, Fetch, panda-gym, your own."""

import importlib
import math
import os
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import sb3_vds  # noqa: F401  (registers the mazes and gymnasium_robotics)
from sb3_vds import CurriculumGoalWrapper, MEGACallback, VDSCallback, VecGoalCurriculum
from sb3_vds.common.evaluation import evaluate_success
from sb3_vds.common.rewards import MINUS_ONE_ZERO, ZERO_ONE, check_return_range, info_success, reward_convention
from sb3_vds.envs.goal_checks import check_candidates
from sb3_vds.envs.goal_sources import GoalSource, builtin_proposer
from sb3_vds.envs.robotics_mazes import robotics_maze_goals, start_radius
from sb3_vds.her.presets import her_original_kwargs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROBOTICS_MAZES = sorted(env_id for env_id in gym.registry if env_id.startswith(("PointMaze_", "AntMaze_")))
SHORT = {"max_episode_steps": 12}


# Statistics (no scipy needed) -------------------------------------------------------------------------


def ks_pvalue(a, b):
    """Two-sample Kolmogorov-Smirnov test, asymptotic p-value."""
    grid = np.sort(np.concatenate([a, b]))
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / len(a)
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / len(b)
    d = np.max(np.abs(cdf_a - cdf_b))
    en = math.sqrt(len(a) * len(b) / (len(a) + len(b)))
    lam = (en + 0.12 + 0.11 / en) * d
    return float(min(1.0, max(0.0, 2 * sum((-1) ** (k - 1) * math.exp(-2 * k * k * lam * lam) for k in range(1, 101)))))


def chi2_pvalue(labels_a, labels_b):
    """Two-sample chi-square test of homogeneity on categorical labels (Wilson-Hilferty p-value)."""
    categories = sorted(set(labels_a) | set(labels_b))
    counts = np.array([[labels.count(c) for c in categories] for labels in (labels_a, labels_b)], dtype=float)
    expected = counts.sum(1, keepdims=True) * counts.sum(0, keepdims=True) / counts.sum()
    statistic = float(np.sum((counts - expected) ** 2 / expected))
    df = len(categories) - 1
    z = ((statistic / df) ** (1 / 3) - (1 - 2 / (9 * df))) / math.sqrt(2 / (9 * df))
    return 0.5 * math.erfc(z / math.sqrt(2))


# Helpers --------------------------------------------------------------------------------------------


def env_goal(env):
    unwrapped = env.unwrapped
    return np.asarray(unwrapped.task.goal if hasattr(unwrapped, "task") else unwrapped.goal)


def check_episodes(venv, steps, seed=0):
    """Step with random actions; check goals, rewards, success and terminal observations at every step."""
    env = VecGoalCurriculum(venv, n_candidates=16)
    env.seed(seed)
    obs = env.reset()
    envs = venv.envs
    dtype = obs["desired_goal"].dtype
    convention = reward_convention(env)
    rng = np.random.default_rng(seed)
    n_starts = env.num_envs
    dones = np.ones(env.num_envs, dtype=bool)  # the reset starts every env's episode
    for _ in range(steps):
        goal_before = obs["desired_goal"].copy()
        internal_before = [env_goal(e).copy() for e in envs]
        obs, rewards, dones, infos = env.step(rng.uniform(-1, 1, size=(env.num_envs, *env.action_space.shape)))
        # The observation's goal is the env's goal.
        np.testing.assert_array_equal(np.array([env_goal(e) for e in envs]).astype(dtype), obs["desired_goal"])
        for i, e in enumerate(envs):
            if dones[i]:
                n_starts += 1
                terminal = infos[i]["terminal_observation"]
                np.testing.assert_array_equal(terminal["desired_goal"], goal_before[i])  # keeps the old goal
                achieved, goal = terminal["achieved_goal"], internal_before[i]
            else:
                achieved, goal = obs["achieved_goal"][i], env_goal(e)
            reward = float(e.unwrapped.compute_reward(achieved, goal, infos[i]))
            assert rewards[i] == pytest.approx(reward)
            reached = 0.0 if convention == MINUS_ONE_ZERO else 1.0
            assert info_success(infos[i]) == float(reward == reached)
    # A goal joins chosen_goals once its episode took a step: those of the episodes begun at the last step wait.
    assert len(env.pending_goals()) == int(np.sum(dones))
    assert len(env.chosen_goals) == n_starts - int(np.sum(dones))
    return env


def check_buffer_goals(venv, learn_steps):
    """The replay buffer stores the chosen goals, the ones the observations showed."""
    env = VecGoalCurriculum(venv, n_candidates=8)
    model = DDPG(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=10**9,
        buffer_size=1000,
        policy_kwargs={"net_arch": [8]},
        seed=0,
    )
    model.learn(learn_steps)
    stored = model.replay_buffer.observations["desired_goal"][: model.replay_buffer.pos]
    chosen = np.array(env.chosen_goals).astype(stored.dtype)
    used = [False] * len(chosen)
    for i in range(env.num_envs):
        # Each env's stored goals, run by run, are chosen goals in the order they were chosen, each chosen once.
        runs = [g for t, g in enumerate(stored[:, i]) if t == 0 or not np.array_equal(g, stored[t - 1, i])]
        where = []
        for goal in runs:
            index = next(k for k, c in enumerate(chosen) if not used[k] and np.array_equal(goal, c))
            used[index] = True
            where.append(index)
        assert where == sorted(where), f"env {i} stored its goals out of the order they were chosen"
    # Every chosen goal of an episode that took a step is stored: the envs' runs account for all of them.
    assert all(used)
    return env


# gymnasium-robotics mazes ---------------------------------------------------------------------------


def test_every_robotics_maze_id_is_built_in():
    assert len(ROBOTICS_MAZES) >= 40
    for env_id in ROBOTICS_MAZES:
        env = gym.make(env_id)
        env.reset(seed=0)
        assert builtin_proposer(env) is robotics_maze_goals, env_id
        goals = GoalSource(env).sample(64, 0)
        cells = np.asarray(env.unwrapped.maze.unique_goal_locations)
        scale = env.unwrapped.maze.maze_size_scaling
        offset = np.min(np.max(np.abs(goals[:, None] - cells[None]), axis=-1), axis=1)
        assert np.all(offset <= env.unwrapped.position_noise_range * scale + 1e-9), env_id  # cell centre + noise
        start = env.unwrapped.reset_pos
        resets = np.asarray(env.unwrapped.maze.unique_reset_locations)
        start_centre = resets[np.argmin(np.linalg.norm(resets - start, axis=1))]
        assert np.all(np.linalg.norm(goals - start_centre, axis=1) > start_radius(env.unwrapped)), env_id
        env.close()


def _own_and_curriculum_episodes(env_id, n):
    own = gym.make(env_id)
    scale = own.unwrapped.maze.maze_size_scaling
    records = {"own": [], "curriculum": []}
    for seed in range(n):
        obs, _ = own.reset(seed=seed)
        records["own"].append((obs["desired_goal"].copy(), obs["achieved_goal"].copy()))
    env = VecGoalCurriculum(DummyVecEnv([lambda: gym.make(env_id)]), n_candidates=4, seed=123)
    env.seed(7)
    for _ in range(n):
        obs = env.reset()
        records["curriculum"].append((obs["desired_goal"][0].copy(), obs["achieved_goal"][0].copy()))
    cell = lambda p: tuple(own.unwrapped.maze.cell_xy_to_rowcol(p).tolist())  # noqa: E731
    return {
        key: {
            "cells": [(cell(g), cell(a)) for g, a in rows],
            "goal_cells": [cell(g) for g, _ in rows],
            "distance": np.array([np.linalg.norm(g - a) for g, a in rows]),
            "within": np.array([np.linalg.norm(g - a) <= 0.45 for g, a in rows]),
            "noise": np.array([(g / scale) % 1.0 for g, _ in rows]),
        }
        for key, rows in records.items()
    }


@pytest.mark.parametrize("env_id", ["PointMaze_UMaze-v3", "PointMaze_Medium_Diverse_GR-v3"])
def test_uniform_curriculum_draws_goals_and_starts_as_the_env_does(env_id):
    stats = _own_and_curriculum_episodes(env_id, 1500)
    own, curriculum = stats["own"], stats["curriculum"]
    assert not own["within"].any() and not curriculum["within"].any()  # no episode starts at its goal
    p_joint = chi2_pvalue(own["cells"], curriculum["cells"])  # (goal cell, start cell) pairs
    p_goal = chi2_pvalue(own["goal_cells"], curriculum["goal_cells"])
    p_distance = ks_pvalue(own["distance"], curriculum["distance"])
    p_noise = [ks_pvalue(own["noise"][:, d], curriculum["noise"][:, d]) for d in range(2)]
    print(f"{env_id}: chi2 joint p={p_joint:.3f}, goal cells p={p_goal:.3f}, KS distance p={p_distance:.3f}, noise {p_noise}")
    assert min(p_joint, p_goal, p_distance, *p_noise) > 0.001


def test_the_distribution_test_detects_goals_drawn_without_the_start_rule():
    # The goals of the env's own distribution, set after reset() without the start rule (sb3_vds 0.4.1's way):
    # some episodes start at their goal, and the chi-square test on (goal cell, start cell) pairs sees it.
    from sb3_vds.envs.robotics_mazes import _env_goal_draws

    env = gym.make("PointMaze_UMaze-v3")
    own, plain = [], []
    rng = np.random.default_rng(0)
    starts_at_goal = 0
    cell = lambda p: tuple(env.unwrapped.maze.cell_xy_to_rowcol(p).tolist())  # noqa: E731
    for seed in range(1500):
        obs, _ = env.reset(seed=seed)
        goal = _env_goal_draws(env.unwrapped, 1, rng)[0]
        own.append((cell(obs["desired_goal"]), cell(obs["achieved_goal"])))
        plain.append((cell(goal), own[-1][1]))
        starts_at_goal += np.linalg.norm(goal - obs["achieved_goal"]) <= 0.45
        assert np.linalg.norm(obs["desired_goal"] - obs["achieved_goal"]) > 0.45
    print(f"goals set without the start rule: {starts_at_goal}/1500 episodes start within 0.45 of their goal")
    assert starts_at_goal > 100
    assert chi2_pvalue(own, plain) < 0.001


def test_a_goal_at_the_start_redraws_the_start_by_the_envs_rule():
    def at_the_start(env, n, rng):
        return np.repeat(env.reset_pos[None], n, axis=0)

    for env_id in ("PointMaze_UMaze-v3", "AntMaze_UMaze-v5"):
        env = VecGoalCurriculum(make_vec_env(env_id, n_envs=2, seed=0, env_kwargs=SHORT), proposer=at_the_start)
        for _ in range(3):
            obs = env.reset()
            for i, e in enumerate(env.venv.envs):
                unwrapped = e.unwrapped
                agent = getattr(unwrapped, "point_env", None) or unwrapped.ant_env
                np.testing.assert_array_equal(obs["desired_goal"][i], unwrapped.goal)
                np.testing.assert_array_equal(obs["achieved_goal"][i], agent.data.qpos[:2])  # the state moved
                assert np.linalg.norm(obs["achieved_goal"][i] - obs["desired_goal"][i]) > 0.45
        obs, *_ = env.step(np.zeros((2, *env.action_space.shape)))
        assert np.all(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"], axis=1) > 0.3)


def test_continuing_task_keeps_the_envs_mid_episode_goals():
    kwargs = {"continuing_task": True, "reset_target": True, "max_episode_steps": 30}
    # The test moves the goal behind the curriculum's back (check_goals would stop it: the env does not show its goal).
    venv = make_vec_env("PointMaze_UMaze-v3", n_envs=1, seed=0, env_kwargs=kwargs)
    env = VecGoalCurriculum(venv, n_candidates=8, check_goals=False)
    obs = env.reset()
    chosen = env.pending_goals()[0].copy()  # chosen at the reset; counted in chosen_goals once played
    unwrapped = env.venv.envs[0].unwrapped
    unwrapped.goal = obs["achieved_goal"][0].copy()  # the ball is on its goal: the env draws the next one
    obs, rewards, dones, infos = env.step(np.zeros((1, 2)))
    assert rewards[0] == 1.0 and infos[0]["success"]
    assert not dones[0]
    reached = obs["desired_goal"][0].copy()  # the env builds this step's observation with the reached goal
    assert np.linalg.norm(unwrapped.goal - reached) > 0.45  # then draws a new goal itself
    new_goal = unwrapped.goal.copy()
    obs, *_ = env.step(np.zeros((1, 2)))
    np.testing.assert_array_equal(obs["desired_goal"][0], new_goal)  # shown from the next step on
    np.testing.assert_array_equal(unwrapped.goal, new_goal)
    assert len(env.chosen_goals) == 1 and np.array_equal(env.chosen_goals[0], chosen)  # not the curriculum's


# Per env family: goals in env, observation and buffer; rewards and success; terminal observations ---------


FAMILIES = {
    "MazeA-v0": {},
    "PointMaze_UMaze-v3": SHORT,
    "AntMaze_UMaze-v5": SHORT,
    "FetchReach-v4": SHORT,
}


@pytest.mark.parametrize("env_id", FAMILIES)
def test_goals_rewards_and_success_follow_the_chosen_goal(env_id):
    venv = make_vec_env(env_id, n_envs=2, seed=0, env_kwargs=FAMILIES[env_id])
    T = venv.envs[0].spec.max_episode_steps
    env = check_episodes(venv, T + 3)
    assert len(env.chosen_goals) == 4
    check_buffer_goals(make_vec_env(env_id, n_envs=2, seed=1, env_kwargs=FAMILIES[env_id]), 2 * T + 4)


def test_subproc_robotics_maze_matches_dummy():
    kwargs = {"env_kwargs": SHORT, "seed": 0}
    dummy = VecGoalCurriculum(make_vec_env("PointMaze_UMaze-v3", n_envs=2, **kwargs), n_candidates=8)
    subproc = VecGoalCurriculum(
        make_vec_env("PointMaze_UMaze-v3", n_envs=2, vec_env_cls=SubprocVecEnv, wrapper_class=CurriculumGoalWrapper, **kwargs),
        n_candidates=8,
    )
    try:
        for env in (dummy, subproc):
            env.seed(3)
            obs = env.reset()
            for _ in range(14):
                obs, *_ = env.step(np.ones((2, 2)))
            np.testing.assert_array_equal(np.array(env.get_attr("goal")), obs["desired_goal"])
        np.testing.assert_array_equal(np.array(dummy.chosen_goals), np.array(subproc.chosen_goals))
        assert len(dummy.chosen_goals) == 4
    finally:
        subproc.close()


# panda-gym --------------------------------------------------------------------------------------------

PANDA_TASKS = ["PandaReach-v3", "PandaPush-v3", "PandaSlide-v3", "PandaPickAndPlace-v3", "PandaStack-v3"]


@pytest.mark.parametrize("env_id", PANDA_TASKS)
def test_panda_candidates_follow_the_tasks_own_sample_goal(env_id):
    importlib.import_module("panda_gym")  # pinned by the tests extra: never skipped
    env = gym.make(env_id)
    env.reset(seed=0)
    task = env.unwrapped.task
    n = 1500
    vectorised = GoalSource(env).sample(n, 0)
    task.np_random = np.random.default_rng(1)
    reference = np.stack([task._sample_goal() for _ in range(n)])
    assert vectorised.shape == reference.shape == (n, task.goal.shape[0])
    for dim in range(reference.shape[1]):
        if np.ptp(reference[:, dim]) == 0:
            np.testing.assert_allclose(vectorised[:, dim], reference[0, dim])
        else:
            assert ks_pvalue(vectorised[:, dim], reference[:, dim]) > 0.001, dim
    env.close()


def test_panda_flip_candidates_are_uniform_rotations():
    importlib.import_module("panda_gym")  # pinned by the tests extra: never skipped
    from scipy.spatial.transform import Rotation

    from sb3_vds.envs.panda import PANDA_GOAL_SAMPLERS

    vectorised = PANDA_GOAL_SAMPLERS["Flip"](None, 2000, np.random.default_rng(0))
    reference = Rotation.random(2000, random_state=1).as_quat()
    for dim in range(4):
        assert ks_pvalue(vectorised[:, dim], reference[:, dim]) > 0.001


@pytest.mark.parametrize("env_id", ["PandaReach-v3", "PandaPush-v3", "PandaStack-v3"])
def test_panda_goals_are_set_in_the_task_and_the_sim(env_id):
    importlib.import_module("panda_gym")  # pinned by the tests extra: never skipped
    venv = make_vec_env(env_id, n_envs=2, seed=0, env_kwargs=SHORT)
    env = check_episodes(venv, 14)
    for e in env.venv.envs:
        task = e.unwrapped.task
        shown = [task.sim.get_base_position(name) for name in (("target1", "target2") if "Stack" in env_id else ("target",))]
        np.testing.assert_allclose(np.concatenate(shown), task.goal, atol=1e-6)
    check_buffer_goals(make_vec_env(env_id, n_envs=2, seed=1, env_kwargs=SHORT), 28)


def _panda_object_positions(env, n_steps):
    """The object's position after each of ``n_steps`` zero-action steps of a seeded vec env."""
    env.seed(3)
    env.reset()
    positions = []
    for _ in range(n_steps):
        obs, *_ = env.step(np.zeros((env.num_envs, 3)))
        positions.append(obs["achieved_goal"].copy())
    return np.array(positions)


def test_seeded_resets_repeat_panda_episodes_from_the_seed():
    importlib.import_module("panda_gym")  # pinned by the tests extra: never skipped
    from sb3_vds.envs.seeded_resets import SeededResets, seed_resets_where_needed

    def push():
        return make_vec_env("PandaPush-v3", n_envs=2, env_kwargs=SHORT, wrapper_class=SeededResets)

    first, second = push(), push()
    try:
        runs = [_panda_object_positions(env, 40) for env in (first, second)]
        # Three auto-resets per env (12-step episodes), each placing the object anew: the same places in both runs.
        np.testing.assert_array_equal(runs[0], runs[1])
        assert len({tuple(np.round(position[0], 6)) for position in runs[0][[11, 23, 35]]}) == 3
        # The seeds come from each env's np_random, which a checkpoint saves (get_random_state): an env given
        # those streams, and reset without a seed as a resumed learn() does, goes on as the original.
        resumed = push()
        for index, generator in enumerate(first.get_attr("np_random")):
            copied = np.random.Generator(type(generator.bit_generator)())
            copied.bit_generator.state = generator.bit_generator.state
            resumed.set_attr("np_random", copied, indices=[index])
        resumed._reset_seeds()
        np.testing.assert_array_equal(resumed.reset()["achieved_goal"], first.reset()["achieved_goal"])
        resumed.close()
    finally:
        first.close()
        second.close()
    env = gym.make("PandaPush-v3")
    assert isinstance(seed_resets_where_needed(env), SeededResets)
    maze = gym.make("MazeA-v0")
    assert seed_resets_where_needed(maze) is maze
    env.close()
    # Without it, the curriculum says what to do (the placements would differ from run to run), pointing at the
    # user's line; SeededResets anywhere among the env's wrappers silences it.
    with pytest.warns(UserWarning, match=r"reseed from OS entropy.*SeededResets") as caught:
        VecGoalCurriculum(make_vec_env("PandaPush-v3", n_envs=1), n_candidates=8).close()
    assert [w.filename for w in caught if "reseed" in str(w.message)] == [__file__]
    for wrapper_class in (SeededResets, lambda env: SeededResets(CurriculumGoalWrapper(env))):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            VecGoalCurriculum(make_vec_env("PandaPush-v3", n_envs=1, wrapper_class=wrapper_class), n_candidates=8).close()


def test_subproc_panda_matches_dummy():
    importlib.import_module("panda_gym")  # pinned by the tests extra: never skipped
    from sb3_vds.envs.seeded_resets import SeededResets

    kwargs = {"env_kwargs": SHORT, "seed": 0}
    # Push, under SeededResets: panda-gym reseeds its task from OS entropy at every reset without a seed, so
    # without it the object lands elsewhere in each run after the first episode (and, within 0.05 of the new
    # goal, ends that episode early).
    dummy = VecGoalCurriculum(make_vec_env("PandaPush-v3", n_envs=2, wrapper_class=SeededResets, **kwargs), n_candidates=8)

    def in_workers(n_envs, wrapper_class):
        # "module:id": each worker imports panda_gym (its own process has not registered the ids).
        venv = make_vec_env("panda_gym:PandaPush-v3", n_envs, vec_env_cls=SubprocVecEnv, wrapper_class=wrapper_class, **kwargs)
        return VecGoalCurriculum(venv, n_candidates=8)

    # The envs of the workers are judged in this process: warned of without SeededResets, not with it.
    with pytest.warns(UserWarning, match=r"reseed from OS entropy") as caught:
        in_workers(1, CurriculumGoalWrapper).close()
    assert [w.filename for w in caught if "reseed" in str(w.message)] == [__file__]
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        subproc = in_workers(2, lambda env: CurriculumGoalWrapper(SeededResets(env)))
    assert not [w for w in seen if "reseed" in str(w.message)]
    try:
        shown = []
        for env in (dummy, subproc):
            env.seed(3)
            obs = env.reset()
            for _ in range(26):
                obs, *_ = env.step(np.zeros((2, 3)))
            shown.append(obs)
        # The same goals and object placements, drawn and set in the workers; in the Dummy env they are the
        # task's (and the sim's) goal.
        np.testing.assert_allclose(
            np.array([e.unwrapped.task.goal for e in dummy.venv.envs]), shown[0]["desired_goal"], atol=1e-6
        )
        for key in ("desired_goal", "achieved_goal", "observation"):
            np.testing.assert_array_equal(shown[0][key], shown[1][key])
        np.testing.assert_array_equal(np.array(dummy.chosen_goals), np.array(subproc.chosen_goals))
        assert len(dummy.chosen_goals) >= 6  # resets at steps 0, 12 and 24, and episodes ended by a success
    finally:
        subproc.close()


# Your own goal env: protocol, errors ------------------------------------------------------------------


class OwnGoals(gym.Wrapper):
    """A user's protocol wrapper on FetchReach: goals in a small box above the table."""

    def sample_goals(self, n, rng):
        return self.unwrapped.initial_gripper_xpos + rng.uniform(-0.05, 0.05, size=(n, 3))

    def set_goal(self, goal):
        self.unwrapped.goal = np.array(goal)


class NoGoalDistribution(gym.Wrapper):
    """Hides Fetch's _sample_goal: sb3_vds knows no goal distribution for it."""

    @property
    def unwrapped(self):
        return self

    goal = property(lambda self: np.zeros(3))
    compute_reward = property(lambda self: self.env.unwrapped.compute_reward)


def test_readme_own_goal_env_snippet_runs():
    page = os.path.join(ROOT, "docs", "guide", "goal_envs.md")
    with open(page) as file:
        section = file.read().split("## Your own goal env", 1)[1].split("\n## ", 1)[0]
    code = re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]
    assert len(code.strip().splitlines()) <= 10
    namespace: dict = {}
    exec(compile(code, page, "exec"), namespace)
    env = namespace["env"]
    obs = env.reset()
    start = env.venv.envs[0].unwrapped.initial_gripper_xpos
    assert np.all(np.abs(obs["desired_goal"] - start) <= 0.1)
    np.testing.assert_array_equal(np.array(env.get_attr("goal")), obs["desired_goal"])


def test_proposer_goals_go_through_the_envs_own_set_goal():
    calls = []

    class Recorded(gym.Wrapper):
        def set_goal(self, goal):
            calls.append(np.array(goal))
            self.unwrapped.goal = np.array(goal)

    def sampler(env, n, rng):
        return env.initial_gripper_xpos + rng.uniform(-0.01, 0.01, size=(n, 3))

    env = VecGoalCurriculum(make_vec_env("FetchReach-v4", n_envs=1, wrapper_class=Recorded), proposer=sampler)
    obs = env.reset()
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0], obs["desired_goal"][0])


@pytest.mark.parametrize(
    ("sampler", "message"),
    [
        (lambda env, n, rng: np.zeros((n, 3)), r"bad_sampler.*shape \(n=4, 2\)"),
        (lambda env, n, rng: np.full((n, 2), np.nan), r"bad_sampler.*NaN/inf"),
        (lambda env, n, rng: np.full((n, 2), 3.0), r"bad_sampler.*outside the env's desired_goal space"),
        (lambda env, n, rng: np.zeros((n, 2)), r"bad_sampler.*inside the maze's walls.*free cells"),
    ],
)
def test_wrong_candidates_name_the_sampler_and_the_fix(sampler, message):
    sampler.__qualname__ = "bad_sampler"
    source = GoalSource(gym.make("MazeA-v0"), sampler)  # MazeA's centre (0, 0) is a wall
    with pytest.raises(ValueError, match=message):
        source.sample(4, 0)


def test_unknown_env_names_the_protocol():
    with pytest.raises(ValueError, match=r"sample_goals\(n, rng\).*set_goal\(goal\).*proposer=.*Your own goal env"):
        GoalSource(NoGoalDistribution(gym.make("FetchReach-v4")))


def failing_sampler(env, n, rng):
    raise ValueError("the user's sampler failed: 42")


def test_worker_errors_reach_the_main_process():
    venv = make_vec_env(
        "MazeA-v0",
        n_envs=2,
        vec_env_cls=SubprocVecEnv,
        wrapper_class=CurriculumGoalWrapper,
        wrapper_kwargs={"proposer": failing_sampler},
    )
    try:
        env = VecGoalCurriculum(venv)
        with pytest.raises(ValueError, match=r"the user's sampler failed: 42(.|\n)*SubprocVecEnv worker"):
            env.reset()
        # The worker is alive: its error came back as a value, and a wall goal is refused with its message.
        with pytest.raises(ValueError, match="not in the free space"):
            env._sources[0].set_goal(np.zeros(2))
        assert env.venv.env_method("curriculum_call", "check") == [None, None]
    finally:
        venv.close()
    broken = make_vec_env(
        lambda: NoGoalDistribution(gym.make("FetchReach-v4")),
        n_envs=1,
        vec_env_cls=SubprocVecEnv,
        wrapper_class=CurriculumGoalWrapper,
    )
    try:
        with pytest.raises(ValueError, match="cannot draw candidate goals"):
            VecGoalCurriculum(broken)
    finally:
        broken.close()


class BreaksInStep(gym.Wrapper):
    def step(self, action):
        raise RuntimeError("the env's own step failed")


def test_a_worker_that_dies_in_step_is_reported_with_the_way_to_its_error():
    venv = make_vec_env("MazeA-v0", n_envs=1, vec_env_cls=SubprocVecEnv, wrapper_class=BreaksInStep)
    env = VecGoalCurriculum(venv, n_candidates=4)
    env.reset()
    with pytest.raises(RuntimeError, match=r"worker process died during step\(\).*stderr.*DummyVecEnv"):
        env.step(np.zeros((1, 2)))
    for process in venv.processes:
        process.join(timeout=10)
    with pytest.raises(ValueError, match=r"set_goal got a goal of shape \(2,\).*has shape \(3,\)"):
        GoalSource(gym.make("FetchReach-v4")).set_goal(np.zeros(2))


class BreaksInReset(gym.Wrapper):
    def reset(self, **kwargs):
        raise ValueError("the env's own reset failed")


class BreaksInLaterResets(gym.Wrapper):
    def reset(self, **kwargs):
        self.resets = getattr(self, "resets", 0) + 1
        if self.resets > 1:
            raise ValueError("the env's own second reset failed")
        return self.env.reset(**kwargs)


def test_an_auto_reset_error_in_a_worker_stops_the_step_that_caused_it():
    # SB3 puts an auto-reset's info into reset_infos, not infos: its error must not leave a placeholder start behind.
    venv = make_vec_env(
        "MazeA-v0", n_envs=2, vec_env_cls=SubprocVecEnv, wrapper_class=_breaks_then_curriculum(BreaksInLaterResets)
    )
    try:
        env = VecGoalCurriculum(venv, n_candidates=4)
        env.reset()
        for _ in range(49):
            env.step(np.zeros((2, 2)))
        with pytest.raises(
            ValueError,
            match=r"second reset failed\n\(raised in the SubprocVecEnv worker by the env's own "
            r"auto-reset after step\(\) of env 0",
        ):
            env.step(np.zeros((2, 2)))  # the 50th step ends both episodes
        assert all(process.is_alive() for process in venv.processes)
    finally:
        venv.close()


def test_float64_goals_on_a_float32_bound_are_inside():
    # float32(0.7) < 0.7: a float64 goal clipped to 0.7 is on the bound once the observation holds it.
    box = gym.spaces.Box(np.array([-1.0, 0.1], np.float32), np.array([1.0, 0.7], np.float32), dtype=np.float32)
    goals = np.clip(np.random.default_rng(0).normal(0.4, 1.0, size=(64, 2)), [-1.0, 0.1], [1.0, 0.7])
    assert float(box.high[1]) < 0.7 and np.sum(goals[:, 1] == 0.7) > 0 and np.sum(goals[:, 1] == 0.1) > 0
    np.testing.assert_array_equal(check_candidates(goals, 64, box, "test"), goals)
    with pytest.raises(ValueError, match="returned 1 goals outside the env's desired_goal space"):
        check_candidates(np.vstack([goals[:63], [[0.0, 0.7 + 1e-6]]]), 64, box, "test")


def _breaks_then_curriculum(breaker):
    return lambda env: CurriculumGoalWrapper(breaker(env))


@pytest.mark.parametrize(
    "breaker, call, error, message",
    [
        (BreaksInStep, "step", RuntimeError, "the env's own step failed"),
        (BreaksInReset, "reset", ValueError, "the env's own reset failed"),
    ],
)
def test_env_errors_inside_a_worker_reach_the_main_process_with_their_message(breaker, call, error, message):
    # With CurriculumGoalWrapper (the documented SubprocVecEnv route) the worker survives and returns its error.
    venv = make_vec_env("MazeA-v0", n_envs=2, vec_env_cls=SubprocVecEnv, wrapper_class=_breaks_then_curriculum(breaker))
    try:
        env = VecGoalCurriculum(venv, n_candidates=4)
        where = rf"\(raised in the SubprocVecEnv worker by the env's own {call}\(\) of env 0; worker traceback:"
        pattern = rf"{message}\n{where}(.|\n)*test_goal_envs.py\", line \d+, in {call}"
        with pytest.raises(error, match=pattern):
            env.reset()
            env.step(np.zeros((2, 2)))
        assert all(process.is_alive() for process in venv.processes)
    finally:
        venv.close()


def test_env_errors_in_a_worker_that_no_curriculum_reads_end_it_as_in_sb3():
    # An evaluation env built with the wrapper, no VecGoalCurriculum around it: no zero-reward step that hides the
    # error (and, as the failed step is not counted by TimeLimit, never ends), the worker dies as SB3's do.
    venv = make_vec_env("MazeA-v0", n_envs=1, vec_env_cls=SubprocVecEnv, wrapper_class=_breaks_then_curriculum(BreaksInStep))
    try:
        venv.reset()
        with pytest.raises((EOFError, BrokenPipeError, ConnectionResetError)):
            venv.step(np.zeros((1, 2)))
        venv.processes[0].join(timeout=10)
        assert not venv.processes[0].is_alive()
    finally:
        venv.closed = True  # its worker is gone: nothing to close


# Reward and success conventions; long episodes ----------------------------------------------------------


def test_reward_conventions_and_return_ranges():
    assert reward_convention(gym.make("MazeA-v0")) == MINUS_ONE_ZERO
    assert reward_convention(gym.make("FetchPush-v4")) == MINUS_ONE_ZERO
    maze = make_vec_env("PointMaze_UMaze-v3", n_envs=2)
    assert reward_convention(maze) == ZERO_ONE
    with pytest.raises(ValueError, match=r"neither sparse -1/0 nor 0/1.*clip_return=False"):
        reward_convention(gym.make("FetchReachDense-v4"))
    # MEGA's cutoff needs them too, and says so in its own terms (it has no clip to turn off).
    dense_env = VecGoalCurriculum(make_vec_env("FetchReachDense-v4"))
    dense = DDPG("MultiInputPolicy", dense_env, replay_buffer_class=HerReplayBuffer)
    with pytest.raises(ValueError, match=r"nor 0/1.*MEGACallback's achievability cutoff.*another curriculum") as raised:
        dense.learn(1, callback=MEGACallback())
    assert "clip_return" not in str(raised.value)
    kwargs = her_original_kwargs("ddpg", env=maze)
    assert kwargs["policy_kwargs"]["return_range"] == pytest.approx((0.0, 300.0))
    assert kwargs["learning_starts"] == 600 and kwargs["gamma"] == pytest.approx(1 - 1 / 300)
    assert her_original_kwargs("sac", env=make_vec_env("MazeA-v0"))["policy_kwargs"]["return_range"] == pytest.approx((-50, 0))
    with pytest.raises(ValueError, match=r"rewards give returns in \(0, 300\).*return_range=\(0, 300\)"):
        check_return_range((-300.0, 0.0), maze, 1 - 1 / 300)
    check_return_range((0.0, 300.0), maze, 1 - 1 / 300)


def test_vds_callback_refuses_a_clip_of_the_wrong_convention():
    env = VecGoalCurriculum(make_vec_env("PointMaze_UMaze-v3", n_envs=1, env_kwargs=SHORT), n_candidates=8)
    wrong = her_original_kwargs("ddpg", max_episode_steps=12)  # built for -1/0 rewards
    model = DDPG(env=env, **{**wrong, "buffer_size": 1000})
    with pytest.raises(ValueError, match="0/1 rewards"):
        model.learn(20, callback=VDSCallback(hidden_sizes=(8,), batch_size=8))
    right = her_original_kwargs("ddpg", env=env)
    model = DDPG(env=env, **{**right, "buffer_size": 1000})
    vds = VDSCallback(hidden_sizes=(8,), batch_size=8)
    model.learn(30, callback=vds)
    assert vds.ensemble.return_range == pytest.approx((0.0, 12.0))


class GoalAtStart(gym.Wrapper):
    """PointMaze whose goal is where the ball starts: a still ball succeeds at every step."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.unwrapped.goal = obs["achieved_goal"].copy()
        return {**obs, "desired_goal": obs["achieved_goal"].copy()}, info


class StandStill:
    def predict(self, obs, deterministic=True):
        return np.zeros((len(obs["desired_goal"]), 2)), None


def test_evaluation_reads_the_success_key_the_env_reports():
    env = make_vec_env("PointMaze_UMaze-v3", n_envs=2, env_kwargs=SHORT, wrapper_class=GoalAtStart)
    assert evaluate_success(StandStill(), env, 4)["success_rate"] == 1.0  # info["success"], not is_success
    assert info_success({"is_success": 1.0}) == 1.0 and info_success({"success": False}) == 0.0 and info_success({}) == 0.0
