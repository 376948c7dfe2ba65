"""MEGA and OMEGA (Pitis et al. 2020): density, proposer, cutoff schedule, alpha, the callback and the CLI."""

import json
import math
import os

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import TINY_CLI, TINY_POLICY, read_rows, tiny_ddpg_her
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_vds import MEGACallback, VecGoalCurriculum, train
from sb3_vds.curricula.base import GoalChoice
from sb3_vds.curricula.mega import density
from sb3_vds.curricula.mega.achievability import CriticValue, CutoffSchedule, value_offset
from sb3_vds.curricula.mega.curriculum import MEGACurriculum
from sb3_vds.curricula.mega.density import GaussianKDE, omega_alpha
from sb3_vds.curricula.mega.replay_goals import DesiredGoalRecord, ReplayGoalProposer, completed_transitions
from sb3_vds.tools.naming import Method, format_method, parse_method

BOX = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
GOAL_SPACES = spaces.Dict({"observation": BOX, "achieved_goal": BOX, "desired_goal": BOX})


def tiny(**extra):
    """A tiny DDPG+HER on 2 MazeA envs: 50-step rollouts, 4 gradient steps each, training from step 100."""
    return tiny_ddpg_her(buffer_size=5_000, seed=0, **extra)


def maze_curriculum(n_envs=2, vec_env_cls=DummyVecEnv):
    return VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=n_envs, seed=0, vec_env_cls=vec_env_cls))


def dict_buffer(achieved, dones, n_envs=1):
    """A DictReplayBuffer holding ``achieved`` ``(steps, n_envs, 2)`` as next achieved goals, with ``dones``."""
    buffer = DictReplayBuffer(len(achieved) + 10, GOAL_SPACES, BOX, n_envs=n_envs)
    dones = np.asarray(dones, dtype=bool).reshape(len(achieved), n_envs)
    for goals, done in zip(np.asarray(achieved, dtype=np.float32), dones, strict=True):
        obs = {key: np.zeros((n_envs, 2), dtype=np.float32) for key in GOAL_SPACES.spaces}
        next_obs = {**obs, "achieved_goal": goals}
        buffer.add(obs, next_obs, np.zeros((n_envs, 2)), np.zeros(n_envs), done, [{} for _ in range(n_envs)])
    return buffer


def constant_values(table):
    """A fake critic: Q of each row looked up by its desired goal's first coordinate (``table(goals) -> q``)."""
    return lambda observations: table(observations["desired_goal"])


def start_obs(n_envs, desired=None):
    obs = {key: np.zeros((n_envs, 2), dtype=np.float32) for key in GOAL_SPACES.spaces}
    if desired is not None:
        obs["desired_goal"] = np.asarray(desired, dtype=np.float32)
    return obs


def choice(n_envs, desired=None):
    """The GoalChoice of ``n_envs`` envs starting at the origin, with their own goals ``desired``."""
    obs = start_obs(n_envs, desired)
    return GoalChoice(obs, obs["desired_goal"].copy(), np.arange(n_envs))


def mega(kde, values, cutoff, offset=0.0, omega=False, alpha=0.0):
    """A MEGA (or OMEGA) curriculum on a fitted density, for its selection alone (no buffer behind it)."""
    empty = ReplayGoalProposer(lambda: dict_buffer(np.zeros((1, 1, 2)), [False]), BOX)
    records = DesiredGoalRecord(2, 10) if omega else None
    curriculum = MEGACurriculum(
        empty, kde, values, cutoff, offset, lambda: 0, np.random.default_rng(0), omega=omega, desired_goals=records
    )
    curriculum.alpha = alpha
    return curriculum


# Density -----------------------------------------------------------------------------------------------


def test_kde_is_the_gaussian_mixture_on_z_scored_goals():
    rng = np.random.default_rng(0)
    samples = rng.normal([2.0, -1.0], [3.0, 0.5], size=(40, 2))
    queries = rng.normal(size=(3, 5, 2))
    mean, std = samples.mean(axis=0), samples.std(axis=0) + 1e-4
    z, zq = (samples - mean) / std, (queries.reshape(-1, 2) - mean) / std
    # By hand: log of the mean over kernels of N(zq; z_j, 0.01 I) in 2-D.
    squared = ((zq[:, None, :] - z[None, :, :]) ** 2).sum(axis=2)
    expected = np.log(np.mean(np.exp(-squared / (2 * 0.01)), axis=1) / (2 * math.pi * 0.01)).reshape(3, 5)
    exact = GaussianKDE(0.1, dtype=th.float64).fit(samples)
    np.testing.assert_allclose(exact.log_density(queries), expected, rtol=1e-9, atol=1e-9)
    # The default float32 kernel sums: within 1e-3.
    np.testing.assert_allclose(GaussianKDE(0.1).fit(samples).log_density(queries), expected, rtol=0, atol=1e-3)
    with pytest.raises(RuntimeError, match="call fit"):
        GaussianKDE().log_density(queries)


@pytest.mark.parametrize("goal_dim", [2, 3, 15])
def test_kde_values_do_not_depend_on_the_pass_size(goal_dim, monkeypatch):
    # Passes are sized for the cache (density._CHUNK_ENTRIES): each query's value must come out the same, to
    # float32's rounding, whether it is computed in one pass, in passes of a few rows, or one by one.
    rng = np.random.default_rng(goal_dim)
    kde = GaussianKDE(0.1).fit(rng.normal(size=(1_000, goal_dim)))
    queries = rng.normal(size=(77, goal_dim)) * 1.5
    values = []
    for entries in (10**9, 25_000, 1):
        monkeypatch.setattr(density, "_CHUNK_ENTRIES", entries)
        values.append(kde.log_density(queries))
    assert np.isfinite(values[0]).all()
    np.testing.assert_allclose(values[1], values[0], rtol=0, atol=1e-3)
    np.testing.assert_allclose(values[2], values[0], rtol=0, atol=1e-3)


def test_density_ranks_a_sparse_region_below_a_dense_one():
    rng = np.random.default_rng(0)
    dense = rng.normal([-0.5, -0.5], 0.05, size=(180, 1, 2))
    sparse = rng.normal([0.6, 0.6], 0.05, size=(20, 1, 2))
    buffer = dict_buffer(np.concatenate([dense, sparse]), np.arange(200) % 50 == 49)
    proposer = ReplayGoalProposer(lambda: buffer, BOX)
    kde = GaussianKDE(0.1).fit(proposer.sample(10_000, rng))
    log_p = kde.log_density(np.array([[-0.5, -0.5], [0.6, 0.6], [0.0, 0.9]]))
    assert log_p[0] > log_p[1] > log_p[2]
    # MEGA picks the sparse candidate when every candidate is within reach.
    selector = mega(kde, constant_values(lambda goals: np.zeros(len(goals))), CutoffSchedule(0.98, 50))
    candidates = np.array([[[-0.5, -0.5], [0.6, 0.6], [-0.45, -0.5]]])
    assert selector.select(choice(1), candidates, np.random.default_rng(0)).chosen.tolist() == [1]


def test_density_heatmaps_show_what_the_selector_scores_over_the_maze():
    from sb3_vds.tools.heatmaps import critic_maps, density_maps, goal_grid

    maze = gym.make("MazeA-v0").unwrapped
    observations, free = goal_grid(maze, resolution=9)
    goals = observations["desired_goal"]
    # Achieved goals around the start: the density falls with the distance from it.
    start = maze.start_position
    kde = GaussianKDE(0.2).fit(np.random.default_rng(0).normal(start, 0.1, size=(500, 2)))
    # A fake critic: Q = -10 x the distance of the goal from the start, so the cutoff (-3) keeps the near goals.
    values = constant_values(lambda g: -10.0 * np.linalg.norm(g - start, axis=1))
    selector = mega(kde, values, CutoffSchedule(0.98, 50))
    before = selector.cutoff.get_state()
    maps = density_maps(selector, maze, resolution=9)
    assert set(maps) == {"free", "log_density", "q", "eligible"} and free.any() and (~free).any()
    for key in ("log_density", "q", "eligible"):
        np.testing.assert_array_equal(np.isnan(maps[key]), ~free)
    distance = np.linalg.norm(goals - start, axis=1)
    np.testing.assert_allclose(maps["q"][free], -10.0 * distance, rtol=1e-6)
    np.testing.assert_array_equal(maps["eligible"][free], (-10.0 * distance >= -3.0).astype(float))
    near, far = distance.argmin(), distance.argmax()
    assert maps["log_density"][free][near] > maps["log_density"][free][far]
    np.testing.assert_allclose(maps["log_density"][free], kde.log_density(goals.astype(np.float64)))
    assert selector.cutoff.get_state() == before  # mapping records nothing
    # Dense rewards (a step's reward -2): Q is divided by the scale before the cutoff, as select reads it.
    selector.value_scale = 2.0
    maps = density_maps(selector, maze, resolution=9)
    np.testing.assert_array_equal(maps["eligible"][free], (-10.0 * distance / 2.0 >= -3.0).astype(float))
    # Uniform goals: the model's critic over the same grid.
    model = DDPG(env=maze_curriculum(), **tiny())
    q = critic_maps(model.policy, maze, resolution=9)
    np.testing.assert_allclose(q["q"][free], CriticValue(model.policy)(observations), rtol=1e-6)


def test_heatmaps_wait_for_the_first_density_fit_then_keep_their_schedule(tmp_path):
    from sb3_vds.tools.heatmaps import HeatmapCallback

    env = maze_curriculum()
    model = DDPG(env=env, **tiny())
    mega = MEGACallback(n_candidates=8, density_samples=200)
    heatmaps = HeatmapCallback(mega, env.venv.envs[0].unwrapped, str(tmp_path), freq=40)
    model.learn(300, callback=[mega, heatmaps])
    steps = sorted(int(name[len("step_") : -len(".npz")]) for name in os.listdir(tmp_path) if name.endswith(".npz"))
    # No map before the first density fit (the first episodes end at step 100), then one per multiple of 40.
    assert steps[0] >= 100 and steps[1:] == list(range(40 * (steps[0] // 40 + 1), 301, 40))
    with np.load(tmp_path / f"step_{steps[-1]}.npz") as data:
        assert {"log_density", "q", "eligible", "free"} <= set(data.files)


# Proposer ----------------------------------------------------------------------------------------------


def test_proposer_draws_achieved_goals_of_completed_episodes_inside_the_goal_space():
    # Env 0 finished its episode at step 3, env 1 is still in its first one: only env 0's 4 transitions count.
    achieved = np.stack([np.linspace(-0.9, 0.9, 6)[:, None].repeat(2, 1), np.full((6, 2), 0.5)], axis=1)
    dones = np.zeros((6, 2), dtype=bool)
    dones[3, 0] = True
    buffer = dict_buffer(achieved, dones, n_envs=2)
    slots, envs = completed_transitions(buffer)
    assert slots.tolist() == [0, 1, 2, 3] and envs.tolist() == [0, 0, 0, 0]
    # A goal outside the desired-goal space's bounds (a block knocked off the table) is never proposed.
    narrow = spaces.Box(-0.5, 1.0, shape=(2,))
    proposer = ReplayGoalProposer(lambda: buffer, narrow)
    candidates = proposer(np.array([0, 1]), 50, np.random.default_rng(0))
    assert candidates.shape == (2, 50, 2)
    assert np.all(candidates >= -0.5) and set(np.round(candidates[..., 0].astype(float), 2).ravel()) == {-0.18, 0.18}
    # goal_filter narrows them further.
    filtered = ReplayGoalProposer(lambda: buffer, narrow, goal_filter=lambda goals: goals[:, 0] > 0)
    assert np.all(filtered(np.array([0]), 20, np.random.default_rng(0)) > 0)
    # Nothing completed: nothing to draw from.
    empty = ReplayGoalProposer(lambda: dict_buffer(achieved, np.zeros((6, 2), dtype=bool), n_envs=2), BOX)
    assert not empty.has_data()
    with pytest.raises(RuntimeError, match="no completed episode"):
        empty(np.array([0]), 5, np.random.default_rng(0))


# Cutoff schedule ---------------------------------------------------------------------------------------


def test_cutoff_excludes_low_value_candidates():
    kde = GaussianKDE(0.1).fit(np.random.default_rng(0).normal(size=(200, 2)) * 0.1)
    cutoff = CutoffSchedule(0.98, 50)
    # The far candidate has the lowest density but Q = -10 < -3: excluded; the next sparsest is chosen.
    values = constant_values(lambda goals: np.where(goals[:, 0] > 0.9, -10.0, -1.0))
    selector = mega(kde, values, cutoff)
    candidates = np.array([[[1.0, 1.0], [0.3, 0.3], [0.0, 0.0]]])
    index, stats = selector.select(choice(1), candidates, np.random.default_rng(0))
    assert index.tolist() == [1]
    assert stats["cutoff"] == -3.0 and stats["excluded_share"] == pytest.approx(1 / 3)
    assert stats["chosen_q"] == -1.0 and stats["alpha"] == 0.0
    # No candidate reaches the cutoff: the one of highest Q.
    selector = mega(kde, constant_values(lambda goals: -10.0 - goals[:, 0]), cutoff)
    assert selector.select(choice(1), candidates, np.random.default_rng(0)).chosen.tolist() == [2]
    # 0/1 rewards: the same cutoff read in that convention (Q + 1/(1 - gamma)).
    offset = value_offset("0/1", 0.98)
    assert offset == pytest.approx(50.0)
    values = constant_values(lambda goals: np.where(goals[:, 0] > 0.9, 40.0, 49.0))
    shifted = mega(kde, values, cutoff, offset)
    index, stats = shifted.select(choice(1), candidates, np.random.default_rng(0))
    assert index.tolist() == [1] and stats["cutoff"] == pytest.approx(47.0)


def test_cutoff_schedule_adapts_every_ten_episodes_within_its_bounds():
    schedule = CutoffSchedule(0.98, 50)
    assert schedule.episode_floor == pytest.approx(-(1 - 0.98**40) / 0.02) and -27.8 < schedule.episode_floor < -27.6
    assert schedule.cutoff == -3.0 and schedule.floor == schedule.episode_floor
    schedule.record([True] * 6)
    assert schedule.cutoff == -3.0  # 6 episodes: no decision yet
    schedule.record([True, False, False, True])  # 8 of 10 reached
    assert schedule.cutoff == -4.0 and schedule.episodes == 0
    schedule.record([True] * 7 + [False] * 3)  # exactly 0.7
    assert schedule.cutoff == -5.0
    schedule.record([True] * 5 + [False] * 5)  # 0.5: unchanged
    assert schedule.cutoff == -5.0
    schedule.record([True] * 3 + [False] * 7)  # exactly 0.3: up
    assert schedule.cutoff == -4.0
    schedule.record([False] * 30)
    assert schedule.cutoff == -3.0  # never above -3
    for _ in range(40):
        schedule.record([True] * 10)
    assert schedule.cutoff == pytest.approx(schedule.episode_floor)  # never below the episode's floor
    # The lowest candidate Q seen floors it too; a step down never raises the cutoff.
    low = CutoffSchedule(0.98, 50)
    low.observe(np.array([-1.0, -4.5]))
    low.record([True] * 10)
    assert low.cutoff == -4.0 and low.floor == -4.5
    low.record([True] * 10)
    assert low.cutoff == -4.5
    low.record([True] * 5)  # half a window, kept across a save
    low.record([True] * 10)
    assert low.cutoff == -4.5
    shallow = CutoffSchedule(0.98, 50)
    shallow.observe(np.array([-1.0]))
    shallow.record([True] * 10)
    assert shallow.cutoff == -3.0
    restored = CutoffSchedule(0.98, 50)
    restored.set_state(low.get_state())
    assert restored.get_state() == low.get_state()


# OMEGA -------------------------------------------------------------------------------------------------


def _log_kde(points, queries, mean, std, h=0.1):
    """log p of a Gaussian KDE by hand, in z-scored units (log-sum-exp: far queries underflow exp)."""
    z, zq = (points - mean) / std, (queries - mean) / std
    exponents = -((zq[:, None, :] - z[None, :, :]) ** 2).sum(axis=2) / (2 * h * h)
    peak = exponents.max(axis=1)
    log_mean = peak + np.log(np.exp(exponents - peak[:, None]).sum(axis=1)) - np.log(len(points))
    return log_mean - np.log(2 * math.pi * h * h)


def test_omega_alpha_is_the_papers_formula():
    rng = np.random.default_rng(0)
    achieved = rng.uniform(-1, 1, size=(10_000, 2))
    # The same distribution: log p_dg and log p_ag agree up to the kernels' noise, b = -3 dominates: alpha = 1.
    assert omega_alpha(GaussianKDE(0.1).fit(achieved), rng.uniform(-1, 1, size=(1_000, 2))) == 1.0
    # Far apart: the achieved goals put almost no density on the desired ones, alpha is small.
    desired = rng.normal([0.5, 0.5], 0.05, size=(60, 2))
    near_start = rng.normal([-0.8, -0.8], 0.1, size=(300, 2))
    kde = GaussianKDE(0.1).fit(near_start)
    alpha = omega_alpha(kde, desired)
    mean, std = near_start.mean(axis=0), near_start.std(axis=0) + 1e-4
    gap = -3.0 + _log_kde(desired, desired, mean, std).mean() - _log_kde(near_start, desired, mean, std).mean()
    assert gap > 10 and alpha == pytest.approx(1.0 / gap, rel=1e-5)


def test_omega_keeps_the_envs_goal_with_probability_alpha_if_reachable():
    kde = GaussianKDE(0.1).fit(np.random.default_rng(0).normal(size=(200, 2)) * 0.1)
    own = np.array([[0.2, 0.2], [0.4, 0.4], [0.6, 0.6]])
    candidates = np.concatenate([np.tile([[[0.0, 0.0], [0.9, 0.9]]], (3, 1, 1)), own[:, None]], axis=1)
    # The third env's own goal is out of reach (Q -10), the others' within.
    values = constant_values(lambda goals: np.where(np.isclose(goals[:, 0], 0.6), -10.0, -1.0))
    selector = mega(kde, values, CutoffSchedule(0.98, 50), omega=True, alpha=1.0)
    index, stats = selector.select(choice(3, own), candidates, np.random.default_rng(0))
    assert index.tolist() == [2, 2, 1]
    assert stats["own_goal_share"] == pytest.approx(2 / 3) and stats["alpha"] == 1.0
    # alpha 0 is MEGA.
    selector.alpha = 0.0
    assert selector.select(choice(3, own), candidates, np.random.default_rng(0)).chosen.tolist() == [1, 1, 1]


# The critic ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["td3", "tqc"])
def test_critic_value_is_the_minimum_over_the_critics_heads(algo):
    from sb3_contrib import TQC
    from stable_baselines3 import TD3
    from stable_baselines3.common.utils import obs_as_tensor

    # No HER here: a plain DictReplayBuffer, whose completed episodes the proposer reads too.
    env = maze_curriculum()
    model = (TD3 if algo == "td3" else TQC)(env=env, **tiny(replay_buffer_class=None, gradient_steps=2))
    callback = MEGACallback(n_candidates=8, density_samples=100)
    model.learn(200, callback=callback)
    assert callback.n_refits == 1 and isinstance(env.curriculum, MEGACurriculum) and env.curriculum is callback.curriculum
    rng = np.random.default_rng(0)
    obs = {key: rng.uniform(-0.9, 0.9, size=(5, 2)).astype(np.float32) for key in GOAL_SPACES.spaces}
    tensors = obs_as_tensor(obs, model.device)
    with th.no_grad():
        actions = model.policy._predict(tensors, deterministic=True)
        q = model.policy.critic(tensors, actions)
        heads = th.cat(q, dim=1) if algo == "td3" else q.mean(dim=2)  # TQC: (B, n_critics, n_quantiles)
    assert heads.shape == (5, 2)
    np.testing.assert_allclose(CriticValue(model.policy, batch_size=2)(obs), heads.amin(dim=1).numpy(), rtol=1e-6)


# The callback ------------------------------------------------------------------------------------------


def _buffer_goals(model):
    slots, envs = completed_transitions(model.replay_buffer)
    return model.replay_buffer.next_observations["achieved_goal"][slots, envs]


@pytest.mark.parametrize("omega", [False, True], ids=["mega", "omega"])
def test_learn_on_maze_a_chooses_achieved_goals_in_free_cells(omega):
    env = maze_curriculum()
    model = DDPG(env=env, **tiny())
    callback = MEGACallback(omega=omega, n_candidates=16, density_samples=500, omega_refit_every=4)
    model.learn(400, callback=callback)
    goals = np.array(env.chosen_goals)
    maze = env.envs[0].unwrapped
    assert len(goals) == 2 + 2 * 3 and np.all(maze.is_free(goals))
    logged = model.logger.name_to_value
    assert logged["mega/cutoff"] == -3.0 and "mega/chosen_log_density" in logged and "mega/chosen_q" in logged
    assert callback.n_refits >= 2 and env.curriculum.omega == omega and env.curriculum.name == ("omega" if omega else "mega")
    assert env.n_candidates == 16
    if omega:
        # alpha fitted from the recorded own goals (every 4 gradient steps here): early on, far from 1.
        assert callback.n_omega_fits >= 1 and 0 < callback.alpha < 1 and logged["mega/alpha"] == callback.alpha
        # The own goals of every episode start: learn()'s reset (2 envs) and the auto-resets, the last step's included.
        assert len(callback.desired_goals) == 2 + 8
    else:
        # MEGA's goals (from the second rollout on) are achieved goals of the buffer.
        stored = _buffer_goals(model)
        assert all(np.any(np.all(np.isclose(stored, goal), axis=1)) for goal in goals[2:])


def test_omega_records_the_own_goals_of_a_learns_reset_only_when_it_resets():
    env = maze_curriculum()
    own_at_resets = []
    reset = env.reset

    def recording_reset():
        obs = reset()
        own_at_resets.append(env.reset_goals.copy())
        return obs

    env.reset = recording_reset
    model = DDPG(env=env, **tiny())
    callback = MEGACallback(omega=True, n_candidates=8, density_samples=200)
    model.learn(200, callback=callback)
    assert len(callback.desired_goals) == 2 + 2 * 2  # the reset's 2 goals, then 2 auto-resets per env
    np.testing.assert_array_equal(callback.desired_goals.goals[:2], own_at_resets[0])
    # Going on (no reset): only the 2 auto-resets of its 100 steps; a new learn() resets both envs again.
    model.learn(100, callback=callback, reset_num_timesteps=False)
    assert len(callback.desired_goals) == 6 + 2 and len(own_at_resets) == 1
    # A training start without a reset keeps the reached-goal flags of the episodes under way (MEGA's cutoff
    # schedule counts them at their end) and records nothing, also for a new callback, which saw no reset.
    callback._reached[:] = True
    callback.on_training_start({}, {})
    assert callback._reached.all() and len(callback.desired_goals) == 8
    fresh = MEGACallback(omega=True, n_candidates=8, density_samples=200)
    fresh.init_callback(model)
    fresh.on_training_start({}, {})
    assert len(fresh.desired_goals) == 0
    model.learn(100, callback=callback)
    assert len(callback.desired_goals) == 8 + 2 + 2 and env.resets == 2 and not callback._reached.all()
    np.testing.assert_array_equal(callback.desired_goals.goals[8:10], own_at_resets[1])


def test_omega_can_keep_the_envs_goal_at_the_reset_that_begins_a_learn():
    env = maze_curriculum()
    model = DDPG(env=env, **tiny())
    callback = MEGACallback(omega=True, n_candidates=8, density_samples=200, omega_refit_every=4)
    model.learn(400, callback=callback)
    # Every goal kept from now on (alpha 1, no fit due, every candidate above the cutoff).
    callback.curriculum.omega_refit_every = 10**6
    callback.curriculum.alpha = 1.0
    callback.cutoff.cutoff = -1e9
    drawn = []
    reset = env.venv.reset

    def spy():
        obs = reset()
        drawn.append(np.array(obs["desired_goal"], copy=True))
        return obs

    env.venv.reset = spy
    before = len(env.chosen_goals)
    model.learn(100, callback=callback)  # reset_num_timesteps: learn() resets the envs
    assert not callback.curriculum._warming_up and len(drawn) == 1
    np.testing.assert_array_equal(np.array(env.chosen_goals[before : before + 2]), drawn[0])


@pytest.mark.parametrize("refit_every, refits", [(1, 2), (1000, 1)])
def test_the_density_is_refitted_right_before_goal_choices_on_its_schedule(refit_every, refits):
    # Training every step: a rollout per step, goal choices only where episodes end (steps 50 and 100 per env).
    env = maze_curriculum()
    model = DDPG(env=env, **tiny(train_freq=(1, "step"), gradient_steps=1, batch_size=8))
    callback = MEGACallback(n_candidates=8, density_samples=100, refit_every=refit_every)
    model.learn(300, callback=callback)
    assert model._n_updates == 100 and callback.n_refits == refits


def test_nothing_is_chosen_from_an_empty_buffer():
    env = maze_curriculum()
    model = DDPG(env=env, **tiny())
    callback = MEGACallback()
    callback.init_callback(model)
    # No completed episode: each episode keeps the goal its env drew (the curriculum's warm-up).
    assert isinstance(env.curriculum, MEGACurriculum) and env.n_candidates == 100
    obs = env.reset()
    np.testing.assert_array_equal(env.pending_goals(), env.reset_goals)
    np.testing.assert_array_equal(obs["desired_goal"], env.reset_goals)
    assert callback.curriculum._warming_up and callback.n_refits == 0
    # The first rollout (no data yet) keeps it so; once episodes are stored, MEGA takes over.
    model.learn(100, callback=callback)
    assert callback.curriculum._warming_up and callback.n_refits == 0
    model.learn(100, callback=callback, reset_num_timesteps=False)
    assert not callback.curriculum._warming_up and callback.n_refits == 1


def test_save_load_round_trip(tmp_path):
    env = maze_curriculum()
    model = DDPG(env=env, **tiny())
    callback = MEGACallback(omega=True, n_candidates=8, density_samples=200, omega_refit_every=8)
    model.learn(400, callback=callback)
    callback.cutoff.record([True])  # a window partly counted, to see it restored
    path = tmp_path / "model"
    model.save(path)
    callback.save(path)
    model.save_replay_buffer(tmp_path / "buffer")

    env2 = maze_curriculum()
    loaded = DDPG.load(path, env=env2)
    loaded.load_replay_buffer(tmp_path / "buffer")
    restored = MEGACallback.load(path, model=loaded)
    assert restored.omega and restored.n_candidates == 8 and restored.density_samples == 200
    assert restored.cutoff.get_state() == callback.cutoff.get_state() and restored.alpha == callback.alpha > 0
    np.testing.assert_array_equal(restored.desired_goals.goals, callback.desired_goals.goals)
    assert env2.get_curriculum_state() == env.get_curriculum_state()
    # The density is refitted from the restored buffer right before the next choice (the next learn's reset).
    assert not restored.density.fitted and env2.curriculum is restored.curriculum and restored.curriculum.omega
    loaded.learn(100, callback=restored, reset_num_timesteps=False)
    assert restored.density.fitted and restored.n_refits > callback.n_refits
    # A saved goal_filter (a callable) must be given again; other settings can be overridden.
    with_filter = MEGACallback(goal_filter=lambda goals: goals[:, 0] < 2)
    with_filter.init_callback(model)
    with_filter.save(path)
    with pytest.raises(ValueError, match="pass goal_filter"):
        MEGACallback.load(path)
    assert MEGACallback.load(path, goal_filter=lambda goals: goals[:, 0] < 1, refit_every=3).refit_every == 3
    # A filter by name is saved by name: the loaded callback builds it again.
    named = MEGACallback(goal_filter="goal-box")
    named.init_callback(model)
    named.save(path)
    assert MEGACallback.load(path).goal_filter == "goal-box"
    with pytest.raises(ValueError, match="holds no MEGA state"):
        model.save(tmp_path / "plain")
        MEGACallback.load(tmp_path / "plain")


def test_subproc_vec_env_and_bad_settings():
    env = maze_curriculum(vec_env_cls=SubprocVecEnv)
    try:
        model = DDPG(env=env, **tiny())
        callback = MEGACallback(n_candidates=8, density_samples=100)
        model.learn(200, callback=callback)
        assert callback.n_refits == 1 and len(env.chosen_goals) == 4
        assert all(env.env_method("is_free", np.array(env.chosen_goals), indices=[0])[0])
    finally:
        env.close()
    for kwargs, error, message in [
        ({"n_candidates": 0}, ValueError, "n_candidates must be at least 1"),
        ({"bandwidth": -1.0}, ValueError, "bandwidth"),
        ({"refit_every": 1.5}, TypeError, "refit_every must be an integer"),
        ({"goal_filter": 3}, TypeError, "goal_filter must be a callable"),
        (
            {"goal_filter": "table"},
            ValueError,
            r"goal_filter='table' is not a built-in filter: use one of \['none', 'goal-box'\]",
        ),
    ]:
        with pytest.raises(error, match=message):
            MEGACallback(**kwargs)
    # N has no upper bound: OMEGA's own goal is one more candidate.
    assert MEGACallback(omega=True, n_candidates=1000).n_candidates == 1000


class _NoGoalSetting(gym.Env):
    """A goal env whose goal sb3_vds cannot set (candidates come from a proposer)."""

    observation_space = GOAL_SPACES
    action_space = BOX

    def reset(self, *, seed=None, options=None):
        return {key: np.zeros(2, dtype=np.float32) for key in GOAL_SPACES.spaces}, {}

    def step(self, action):
        return self.reset()[0], -1.0, False, False, {}

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -(np.linalg.norm(achieved_goal - desired_goal, axis=-1) > 0.1).astype(np.float32)


def test_an_env_that_cannot_take_an_achieved_goal_is_refused_at_attach_time():
    venv = DummyVecEnv([lambda: gym.wrappers.TimeLimit(_NoGoalSetting(), 10)])
    env = VecGoalCurriculum(venv, proposer=lambda env, n, rng: rng.uniform(-1, 1, size=(n, 2)))
    model = DDPG(env=env, **tiny(learning_starts=10, train_freq=(10, "step")))
    with pytest.raises(ValueError, match=r"env 0 \(_NoGoalSetting\) has no set_goal\(goal\) method.*To fix it"):
        MEGACallback().init_callback(model)


# Names and the CLI -------------------------------------------------------------------------------------


def test_the_goal_box_keeps_achieved_goals_where_the_env_draws_its_goals():
    from sb3_vds.curricula.mega.replay_goals import GOAL_FILTERS

    env = VecGoalCurriculum(make_vec_env("FetchPush-v4", n_envs=1, seed=0), n_candidates=8)
    inside = GOAL_FILTERS["goal-box"](env, np.random.default_rng(0))
    goals = env.draw_env_goals(200, seed=1)
    assert inside(goals).all()  # the env's own goals, another draw
    table = goals[0]
    offsets = np.array([[0, 0, -0.3], [0, 0, 0.2], [0.5, 0, 0], [0, 0, 0.002]])
    # Knocked off the table, lifted, far off, and resting on the table a little above the goals' height.
    assert inside(table + offsets).tolist() == [False, False, False, True]
    env.close()
    # Trained with it on the maze (whose box is the maze): the chosen goals pass it.
    maze = maze_curriculum()
    callback = MEGACallback(n_candidates=8, density_samples=100, goal_filter="goal-box")
    DDPG(env=maze, **tiny()).learn(300, callback=callback)
    chosen = np.array(maze.chosen_goals)
    assert len(chosen) > 2 and GOAL_FILTERS["goal-box"](maze, np.random.default_rng(1))(chosen).all()


def test_method_names_spell_mega_and_omega():
    assert format_method(parse_method("ddpg+her+omega[goal-filter=goal-box]")) == "ddpg+her+omega[goal-filter=goal-box]"
    assert parse_method("ddpg+her+mega[goal-filter=goal-box]").curriculum_kwargs() == {"goal_filter": "goal-box"}
    assert format_method(Method(curriculum="mega", mega=(("goal_filter", "none"),))) == "ddpg+her+mega"
    for name in ("ddpg+her+mega", "ddpg+her+omega", "sac+her+omega[sb3]", "ddpg+mega"):
        assert format_method(parse_method(name)) == name
    assert format_method(Method(curriculum="mega")) == "ddpg+her+mega"
    with pytest.raises(ValueError, match="Only the vds curriculum has an ensemble"):
        parse_method("ddpg+her+mega[ensemble-size=5]")


@pytest.mark.parametrize("curriculum", ["mega", "omega"])
def test_cli_trains_and_resumes(curriculum, tmp_path, capsys):
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--curriculum", curriculum, "--timesteps", "200", "--eval-freq", "100"]
    args += ["--log-dir", log_dir, *TINY_CLI, *TINY_POLICY]
    assert train.main(args) == 0
    assert train.main([*args[:5], "300", *args[6:], "--resume"]) == 0
    rows = read_rows(os.path.join(log_dir, "evaluations.csv"))
    assert [int(row["timesteps"]) for row in rows] == [100, 200, 300]
    with open(os.path.join(log_dir, "summary.json")) as file:
        summary = json.load(file)
    assert summary["method"] == f"ddpg+her+{curriculum}[net-arch=16]" and summary["timesteps"] == 300
    assert summary["unreachable_goal_share"] == 0.0 and summary["curriculum_update_seconds"] > 0
    progress = read_rows(os.path.join(log_dir, "progress.csv"))
    assert any(row.get("mega/cutoff") for row in progress)
    # The ensemble's options stay VDS's.
    with pytest.raises(SystemExit):
        train.main([*args[:6], "--log-dir", str(tmp_path / "other"), "--ensemble-size", "5"])
    assert f"only --curriculum vds has an ensemble to set, this run is --curriculum {curriculum}" in capsys.readouterr().err
