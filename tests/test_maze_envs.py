import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sb3_vds
from sb3_vds.envs.layouts import MAZE_LAYOUTS
from sb3_vds.envs.maze import GRID_SIZE, MazeEnv, cell_to_position, position_to_cell

MAZE_IDS = [f"{name}-v0" for name in MAZE_LAYOUTS]


def reference_step(position, action, free_mask):
    """An independent reading of the facts file's dynamics, to compare trajectories with."""
    position = np.array(position, dtype=np.float64)
    delta = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * 0.1 / 10
    for _ in range(10):
        new = position + delta
        cell = np.clip(np.floor((new + 1) / 2 * 13), 0, 12).astype(int)
        if np.any(np.abs(new) > 1) or not free_mask[cell[0], cell[1]]:
            break
        position = new
    return position


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_registered_and_checked(env_id):
    env = gym.make(env_id)
    assert env.spec.max_episode_steps == 50
    assert env.spec.entry_point == "sb3_vds.envs.maze:MazeEnv"
    gym_check_env(env.unwrapped)
    # SB3 looks compute_reward up on the outermost wrapper (gymnasium 1.x no longer forwards it): check the env itself.
    sb3_check_env(gym.make(env_id).unwrapped)
    obs_space = env.observation_space
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert obs_space[key].dtype == np.float32 and obs_space[key].shape == (2,)
    assert env.action_space.shape == (2,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)


def test_register_envs_like_gymnasium_robotics():
    gym.register_envs(sb3_vds)
    sb3_vds.envs.register_envs()  # idempotent
    assert all(env_id in gym.registry for env_id in MAZE_IDS)


def test_start_and_coordinates():
    env = MazeEnv("MazeA")
    obs, _ = env.reset(seed=0)
    # S is row 1, column 1 of MazeA: p0 along rows, p1 along columns, centre of the cell.
    assert env.start_cell == (1, 1)
    np.testing.assert_allclose(obs["observation"], [-1 + 3 / 13, -1 + 3 / 13], rtol=1e-6)
    env_b = MazeEnv("MazeB")
    obs_b, _ = env_b.reset(seed=0)
    np.testing.assert_allclose(obs_b["observation"], [-1 + 3 / 13, -1 + 23 / 13], rtol=1e-6)
    assert tuple(position_to_cell(obs_b["observation"])) == (1, 11)
    # Moving along +p0 (down the rows) for one full-speed step travels 0.1.
    obs_b2, *_ = env_b.step(np.array([1.0, 0.0]))
    np.testing.assert_allclose(obs_b2["observation"] - obs_b["observation"], [0.1, 0.0], atol=1e-6)


@pytest.mark.parametrize("direction", [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_walls_block_every_direction_at_full_speed(direction):
    env = MazeEnv("MazeA")
    env.reset(seed=0)
    action = np.array(direction, dtype=np.float32)
    for _ in range(200):
        before = env.position.copy()
        env.step(action)
        assert env.is_free(env.position)
        moved = env.position - before
        # Motion is along the action (never sideways) and at most one full step.
        assert np.all(np.sign(moved[moved != 0]) == np.sign(action[moved != 0]))
        assert np.linalg.norm(moved) <= np.linalg.norm(action) * 0.1 + 1e-9
    # Pushed into a wall, the particle is stuck against it: a further step does not move it.
    stuck = env.position.copy()
    env.step(action)
    np.testing.assert_array_equal(env.position, stuck)


def test_corner_stops_diagonal_motion():
    env = MazeEnv("MazeA")
    env.reset(seed=0)
    # S (1, 1) is enclosed by walls on row 0, column 0 and column 2: push up-left into the corner.
    for _ in range(30):
        env.step(np.array([-1.0, -1.0]))
    cell = position_to_cell(env.position)
    assert tuple(cell) == (1, 1)
    # The particle is within one sub-step of both walls (cell (1,1) starts at -1 + 2/13).
    low = -1 + 2 / 13
    assert np.all(env.position - low < 0.01 + 1e-9)


def test_matches_independent_reference_dynamics():
    env = MazeEnv("MazeB")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    position = env.position.copy()
    for _ in range(500):
        action = rng.uniform(-1.5, 1.5, size=2)
        env.step(action)
        position = reference_step(position, action, env.free_mask)
        np.testing.assert_array_equal(env.position, position)


@pytest.mark.parametrize("name", list(MAZE_LAYOUTS))
def test_random_full_speed_steps_stay_free(name):
    env = MazeEnv(name)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    actions = rng.choice([-1.0, 1.0], size=(10_000, 2)) * rng.uniform(0.5, 1.0, size=(10_000, 1))
    for action in actions:
        env.step(action)
        assert env.is_free(env.position)
        assert env.is_reachable(env.position)


@pytest.mark.parametrize("name", list(MAZE_LAYOUTS))
def test_goals_in_free_cells_and_cover_all(name):
    env = MazeEnv(name)
    goals = env.sample_goals(20_000, seed=0)
    assert goals.shape == (20_000, 2) and goals.dtype == np.float32
    assert np.all(env.is_free(goals))
    cells = position_to_cell(goals)
    counts = np.zeros((GRID_SIZE, GRID_SIZE), dtype=int)
    np.add.at(counts, (cells[:, 0], cells[:, 1]), 1)
    assert np.all(counts[env.free_mask] > 0)
    assert np.all(counts[~env.free_mask] == 0)
    # Uniform over free cells: every cell's share is within 5 standard deviations of 1 / n_free.
    n_free = env.free_mask.sum()
    expected = len(goals) / n_free
    sd = np.sqrt(expected * (1 - 1 / n_free))
    assert np.all(np.abs(counts[env.free_mask] - expected) < 5 * sd)
    # Reset-drawn goals follow the same rule.
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        assert env.is_free(obs["desired_goal"])


def test_reward_success_and_batched_compute_reward_agree():
    env = MazeEnv("MazeB")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    achieved, desired, rewards, successes = [], [], [], []
    for step in range(300):
        if step % 50 == 0:
            # Goals in the start cell (half-width 1/13), so that both rewards occur.
            obs, _ = env.reset(options={"goal": env.start_position + rng.uniform(-0.07, 0.07, size=2)})
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, size=2))
        assert not terminated and not truncated
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        rewards.append(reward)
        successes.append(info["is_success"])
    rewards_arr = np.array(rewards)
    batched = env.compute_reward(np.array(achieved), np.array(desired), None)
    np.testing.assert_array_equal(batched, rewards_arr)
    np.testing.assert_array_equal(np.array(successes), rewards_arr + 1)
    assert set(np.unique(rewards_arr)) == {-1.0, 0.0}
    # Any leading batch shape.
    batch = env.compute_reward(np.zeros((3, 4, 2)), np.full((3, 4, 2), 0.05), None)
    assert batch.shape == (3, 4) and np.all(batch == 0)
    assert env.compute_reward(np.zeros(2), np.array([0.2, 0.0]), None) == -1


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_seeding_reproduces(env_id):
    def rollout(seed):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        trajectory = [obs["desired_goal"]]
        for _ in range(120):
            obs, *_ = env.step(env.action_space.sample())
            trajectory.append(obs["observation"])
            trajectory.append(obs["desired_goal"])
        return np.array(trajectory)

    np.testing.assert_array_equal(rollout(7), rollout(7))
    assert not np.array_equal(rollout(7), rollout(8))


def test_mazec_centre_unreachable():
    env = MazeEnv("MazeC")
    # The enclosed centre: rows 4-8, columns 4-8 of the layout are free and cut off by walls.
    centre = np.zeros_like(env.free_mask)
    centre[4:9, 4:9] = True
    centre &= env.free_mask
    assert centre.sum() == 25
    assert not np.any(env.reachable_mask[centre])
    assert env.free_mask.sum() == 97 and env.reachable_mask.sum() == 72
    assert not env.is_reachable(cell_to_position(np.array([6, 6])))
    assert env.is_free(cell_to_position(np.array([6, 6])))
    for name in ("MazeA", "MazeB"):
        other = MazeEnv(name)
        np.testing.assert_array_equal(other.reachable_mask, other.free_mask)
    # Walking anywhere for a long time never enters the centre.
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(5000):
        env.step(rng.uniform(-1, 1, size=2))
        assert env.is_reachable(env.position)


@pytest.mark.parametrize("env_id", MAZE_IDS)
def test_render_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (208, 208, 3) and image.dtype == np.uint8
    unwrapped = env.unwrapped
    # Walls are dark where the layout has walls, light where free (cell centres).
    for i in range(13):
        for j in range(13):
            pixel = image[i * 16 + 1, j * 16 + 1]
            assert (pixel.max() < 100) == (not unwrapped.free_mask[i, j])
    # The agent is drawn red at its position.
    row, col = ((unwrapped.position + 1) / 2 * 208).astype(int)
    assert tuple(image[row, col]) == (220, 40, 40)
    no_render = gym.make(env_id)
    no_render.reset(seed=0)
    assert no_render.render() is None


def test_chosen_goal_via_options():
    env = gym.make("MazeA-v0")
    goal = cell_to_position(np.array([4, 4])).astype(np.float32)
    obs, _ = env.reset(seed=0, options={"goal": goal})
    np.testing.assert_array_equal(obs["desired_goal"], goal)
    np.testing.assert_array_equal(env.unwrapped.goal, goal)
    obs, reward, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(obs["desired_goal"], goal)
    assert reward == -1 and info["is_success"] == 0
    # A goal at the start is reached at once.
    obs, _ = env.reset(options={"goal": env.unwrapped.start_position})
    _, reward, _, _, info = env.step(np.zeros(2))
    assert reward == 0 and info["is_success"] == 1


@pytest.mark.parametrize("bad_goal", [[-0.99, -0.99], [1.5, 0.0], [0.0], [np.nan, 0.0]])
def test_goal_outside_free_space_is_an_error(bad_goal):
    env = gym.make("MazeA-v0")
    with pytest.raises(ValueError, match=r"goal|Goal"):
        env.reset(options={"goal": np.array(bad_goal)})
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"start": np.zeros(2)})
    with pytest.raises(ValueError, match="Unknown maze"):
        MazeEnv("MazeZ")
    # A custom layout's messages do not name the default maze.
    with pytest.raises(ValueError, match="free space of custom maze"):
        MazeEnv(layout=MAZE_LAYOUTS["MazeB"]).reset(options={"goal": np.array([-0.99, -0.99])})
