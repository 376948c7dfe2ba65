"""SB3's own goal envs and a user's (#39): SB3's test_her.py scenarios on BitFlippingEnv with uniform goals, VDS and
MEGA (MultiBinary and image goals, SubprocVecEnv, save/load); goals that must take effect; envs without a time limit
or with dense rewards; highway-env's parking-v0 with its adapter and goal map."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium as gym
import highway_env  # noqa: F401  (registers parking-v0; pinned by the tests extra)
import numpy as np
import pytest
from conftest import TINY_ZOO, cli_refusal
from gymnasium import spaces
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import sb3_vds.zoo
from sb3_vds import CurriculumGoalWrapper, MEGACallback, VDSCallback, VecGoalCurriculum
from sb3_vds.common.rewards import reward_convention
from sb3_vds.envs.goal_sources import GoalSource, builtin_goal_map

N_BITS = 4


class BitGoals(gym.Wrapper):
    """SB3's BitFlippingEnv has one goal (all ones): this wrapper gives it a distribution (any bit vector) and a
    set_goal, in the goal's observed form (bits, or the image of them)."""

    def sample_goals(self, n: int, rng: np.random.Generator) -> np.ndarray:
        env = self.env.unwrapped
        bits = rng.integers(0, 2, size=(n, len(env.desired_goal))).astype(env.desired_goal.dtype)
        return np.stack([env.convert_if_needed(row) for row in bits])

    def set_goal(self, goal: np.ndarray) -> None:
        env = self.env.unwrapped
        env.desired_goal = env.convert_to_bit_vector(np.asarray(goal), 1)[0].astype(env.desired_goal.dtype)


def bit_flipping(image: bool = False, discrete: bool = False) -> gym.Env:
    return BitGoals(BitFlippingEnv(n_bits=N_BITS, continuous=True, image_obs_space=image, discrete_obs_space=discrete))


def curriculum_callback(name: str):
    # BitFlippingEnv has no spec time limit: MEGA's cutoff needs T. Its density on 500 of the buffer's achieved goals,
    # not 10,000: a fit on 10,000 image goals (1296 values each) takes a quarter of a second, at every gradient step.
    mega = MEGACallback(max_episode_steps=N_BITS, density_samples=500)
    return {"uniform": None, "vds": VDSCallback(), "mega": mega}[name]


def sac(env, **kwargs) -> SAC:
    return SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=50,
        buffer_size=2_000,
        batch_size=32,
        policy_kwargs=dict(net_arch=[32]),
        seed=0,
        **kwargs,
    )


# SB3's test_her.py scenarios -----------------------------------------------------------------------------


@pytest.mark.parametrize("curriculum", ["uniform", "vds", "mega"])
@pytest.mark.parametrize("image", [False, True], ids=["multibinary", "image"])
def test_bit_flipping_goals_of_any_shape(curriculum, image):
    env = VecGoalCurriculum(DummyVecEnv([lambda: bit_flipping(image)]), n_candidates=16)
    model = sac(env)
    model.learn(150, callback=curriculum_callback(curriculum))
    chosen = np.asarray(env.chosen_goals)
    shape = (1, 36, 36) if image else (N_BITS,)
    assert chosen.shape[1:] == shape and len(chosen) >= 150 // N_BITS
    assert env.goals_checked >= 3  # the env took every goal checked: observation and reward
    if image:
        assert set(np.unique(chosen)) <= {0, 255}
    else:
        assert set(np.unique(chosen)) <= {0, 1} and len({tuple(goal) for goal in chosen}) > 1
    if curriculum == "mega":
        # Past its warm-up, MEGA's goals are achieved goals of the buffer (bit vectors the agent reached).
        assert callback_n_refits(model) > 0


def test_image_goal_distances_are_not_wrapped_around():
    # Seeded starts (seed 1) and goals (seed 0; one seed for both makes the start the goal): an unseeded start could
    # have no pixel darker than the goal's.
    venv = make_vec_env(bit_flipping, n_envs=1, seed=1, vec_env_cls=DummyVecEnv, env_kwargs=dict(image=True))
    env = VecGoalCurriculum(venv, n_candidates=16, seed=0)
    obs = env.reset()
    (stats,) = env.pop_goal_stats()
    # uint8 images: 0 - 255 wraps to 1 in their own dtype; the distance is that of the pixel values.
    difference = obs["achieved_goal"][0].astype(np.float64) - obs["desired_goal"][0].astype(np.float64)
    assert np.any(difference < 0)
    assert stats["goal_distance"] == pytest.approx(np.linalg.norm(difference))


def callback_n_refits(model) -> int:
    goal_env = model.get_env()
    return goal_env.curriculum.n_refits


@pytest.mark.parametrize("curriculum", ["uniform", "vds", "mega"])
@pytest.mark.parametrize("image", [False, True], ids=["multibinary", "image"])
def test_bit_flipping_under_subproc(curriculum, image):
    venv = make_vec_env(bit_flipping, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, env_kwargs=dict(image=image))
    env = VecGoalCurriculum(venv, n_candidates=16)
    try:
        model = sac(env, train_freq=4)
        model.learn(120, callback=curriculum_callback(curriculum))
        assert len(env.chosen_goals) >= 2 * 120 // (2 * N_BITS) and env.goals_checked >= 6
    finally:
        env.close()


@pytest.mark.parametrize("curriculum", ["uniform", "vds", "mega"])
@pytest.mark.parametrize("n_envs", [1, 2])
def test_bit_flipping_save_load_and_learn_on(curriculum, n_envs, tmp_path):
    # SB3's test_save_load_replay_buffer: one env and two.
    env = VecGoalCurriculum(DummyVecEnv([bit_flipping] * n_envs), n_candidates=16)
    model = sac(env)
    callback = curriculum_callback(curriculum)
    model.learn(100, callback=callback)
    model.save(tmp_path / "model")
    if callback is not None:
        callback.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    env2 = VecGoalCurriculum(DummyVecEnv([bit_flipping] * n_envs), n_candidates=16)
    loaded = SAC.load(tmp_path / "model", env=env2)
    loaded.load_replay_buffer(tmp_path / "buffer")
    restored = None if callback is None else type(callback).load(tmp_path / "model", model=loaded)
    loaded.learn(60, callback=restored, reset_num_timesteps=False)
    assert loaded.num_timesteps >= 160 and len(env2.chosen_goals) > 0 and env2.goals_checked > 0


@pytest.mark.parametrize("curriculum", ["uniform", "vds"])
def test_discrete_goals_work_with_uniform_and_vds_and_are_refused_by_mega(curriculum):
    env = VecGoalCurriculum(DummyVecEnv([lambda: bit_flipping(discrete=True)]), n_candidates=8)
    obs = env.reset()
    assert np.shape(obs["desired_goal"]) == (1,) and 0 <= int(obs["desired_goal"][0]) < 2**N_BITS
    model = sac(env)
    callback = curriculum_callback(curriculum)
    model.learn(120, callback=callback)
    assert np.asarray(env.chosen_goals).shape[1:] == ()
    if curriculum == "vds":
        # The ensemble's own normaliser sees the goal one-hot, as SB3's preprocessing gives it to the policy: 16
        # features whose means sum to 1 (the raw index broadcast to 16 features would give 16 equal means).
        stats = callback.ensemble.obs_normalizer.stats["desired_goal"]
        assert stats.mean.shape == (2**N_BITS,) and float(stats.mean.sum()) == pytest.approx(1.0, abs=1e-5)
        assert float(stats.mean.max()) < 1.0 and callback.ensemble.features(model.policy.obs_to_tensor(obs)[0]).shape[1] == (
            3 * 2**N_BITS
        )
    with pytest.raises(ValueError, match=r"MEGACallback .*Box or MultiBinary .*Discrete\(16\): use VDSCallback"):
        sac(VecGoalCurriculum(DummyVecEnv([lambda: bit_flipping(discrete=True)]))).learn(10, callback=MEGACallback())


def test_the_ensembles_own_normaliser_sees_multidiscrete_and_image_keys_as_the_policy_does():
    from sb3_vds.curricula.vds.ensemble import QEnsemble

    image = spaces.Box(0, 255, (1, 36, 36), np.uint8)
    space = spaces.Dict({"observation": spaces.MultiDiscrete([3, 4]), "achieved_goal": image, "desired_goal": image})

    class Spaces(gym.Env):
        observation_space, action_space = space, spaces.Box(-1, 1, (2,), np.float32)

    ensemble = QEnsemble(SAC("MultiInputPolicy", Spaces(), buffer_size=10).policy, gamma=0.98, hidden_sizes=(8,))
    space.seed(0)
    batch = {key: np.stack([sample[key] for sample in (space.sample() for _ in range(64))]) for key in space.spaces}
    ensemble.update_normalizer(batch)
    stats = ensemble.obs_normalizer.stats
    # One-hot MultiDiscrete (3 + 4 features, each part's means summing to 1), images in [0, 1].
    assert stats["observation"].mean.shape == (7,) and float(stats["observation"].mean[:3].sum()) == pytest.approx(1.0)
    assert float(stats["desired_goal"].mean.max()) <= 1.0 and float(stats["desired_goal"].mean.mean()) > 0.3
    assert ensemble.preprocessed_keys() == ["achieved_goal", "desired_goal", "observation"]  # a Dict space sorts its keys


def test_a_vds_state_of_raw_discrete_statistics_is_refused(tmp_path):
    # A state saved before the own normaliser took preprocessed inputs has statistics of the raw index.
    env = VecGoalCurriculum(DummyVecEnv([lambda: bit_flipping(discrete=True)]), n_candidates=8)
    model = sac(env)
    callback = VDSCallback()
    model.learn(60, callback=callback)
    state = callback.get_state()
    del state["normalizer_inputs"]
    callback.get_state = lambda: state
    model.save(tmp_path / "model")
    callback.save(tmp_path / "model")
    raw = r"normaliser took the raw values of \['achieved_goal', 'desired_goal', 'observation'\] \(a Discrete index"
    with pytest.raises(ValueError, match=raw):
        VDSCallback.load(tmp_path / "model", model=SAC.load(tmp_path / "model", env=env))


def test_candidates_in_the_wrong_shape_are_refused_with_the_shapes_that_work():
    class WrongShape(BitGoals):
        def sample_goals(self, n, rng):
            return np.zeros((n, 36, 36), dtype=np.uint8)

    with pytest.raises(ValueError, match=r"shape \(n=16, 1, 36, 36\) or \(n=16, 1296\).*got \(16, 36, 36\)"):
        VecGoalCurriculum(
            DummyVecEnv([lambda: WrongShape(BitFlippingEnv(4, continuous=True, image_obs_space=True))]), n_candidates=16
        ).reset()


# Goals that must take effect ----------------------------------------------------------------------------------


class FetchIdiomEnv(gym.Env):
    """A user's env in the Fetch idiom: ``reset()`` first sets ``self.goal = self._sample_goal()``. With
    ``copy=True`` its steps read another copy of the goal (``_goal``), so a goal set in ``goal`` has no effect."""

    def __init__(self, copy: bool = False, max_episode_steps: int = 20):
        box = spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.copy, self.max_episode_steps = copy, max_episode_steps

    def _sample_goal(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, 2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.position, self.t = np.zeros(2), 0
        self.goal = self._sample_goal()
        self._goal = self.goal.copy()
        return self._obs(), {}

    def _target(self) -> np.ndarray:
        return self._goal if self.copy else self.goal

    def _obs(self):
        return dict(observation=self.position.copy(), achieved_goal=self.position.copy(), desired_goal=self._target().copy())

    def compute_reward(self, achieved, desired, info):
        return -(np.linalg.norm(np.asarray(achieved) - np.asarray(desired), axis=-1) > 0.1).astype(np.float64)

    def step(self, action):
        self.position = np.clip(self.position + 0.1 * np.asarray(action), -1.0, 1.0)
        self.t += 1
        reward = float(self.compute_reward(self.position, self._target(), {}))
        return self._obs(), reward, reward == 0.0, self.t >= self.max_episode_steps, {"is_success": reward == 0.0}


def test_a_fetch_idiom_env_is_taken_and_its_goals_checked():
    env = VecGoalCurriculum(DummyVecEnv([FetchIdiomEnv] * 2), n_candidates=8)
    sac(env).learn(200, callback=VDSCallback())
    assert env.goals_checked >= 6
    assert "goal attribute of FetchIdiomEnv" in env._sources[0].goal_setter


class ImageObservationEnv(FetchIdiomEnv):
    """A user's visual env: the observation is a 36 x 36 image of the point (SB3's CNN extractor takes it), the goals
    are the point's coordinates."""

    def __init__(self):
        super().__init__()
        goal = self.observation_space["desired_goal"]
        image = spaces.Box(0, 255, (1, 36, 36), np.uint8)
        self.observation_space = spaces.Dict(observation=image, achieved_goal=goal, desired_goal=goal)

    def _obs(self):
        image = np.zeros((1, 36, 36), np.uint8)
        row, col = np.rint((self.position + 1.0) / 2.0 * 35).astype(int)
        image[0, row, col] = 255
        return dict(observation=image, achieved_goal=self.position.copy(), desired_goal=self._target().copy())


@pytest.mark.parametrize("curriculum", ["uniform", "vds", "mega"])
def test_image_observations_with_vector_goals(curriculum):
    env = VecGoalCurriculum(DummyVecEnv([ImageObservationEnv] * 2), n_candidates=8)
    model = sac(env)
    callback = {"uniform": None, "vds": VDSCallback(), "mega": MEGACallback(max_episode_steps=20)}[curriculum]
    model.learn(200, callback=callback)
    assert np.asarray(env.chosen_goals).shape[1:] == (2,) and env.goals_checked >= 6
    if curriculum == "vds":
        # The ensemble sees the image as the policy does (scaled to [0, 1]) beside the two goals' coordinates.
        stats = callback.ensemble.obs_normalizer.stats
        assert stats["observation"].mean.shape == (1296,) and 0.0 < float(stats["observation"].mean.max()) <= 1.0
        features = callback.ensemble.features(model.policy.obs_to_tensor(env.reset())[0])
        assert features.shape == (2, 1296 + 2 + 2)
    if curriculum == "mega":
        assert callback_n_refits(model) > 0


def test_a_goal_that_does_not_take_effect_stops_training_naming_env_and_attribute():
    env = VecGoalCurriculum(DummyVecEnv([lambda: FetchIdiomEnv(copy=True)] * 2), n_candidates=8)
    with pytest.raises(
        RuntimeError,
        match=r"FetchIdiomEnv \(env 0\) did not take the goal .* goal attribute of "
        r"FetchIdiomEnv.*desired_goal is \[.*\]; the goal set was \[.*check_goals=False",
    ):
        sac(env).learn(100)
    # Switched off, the run goes on (for envs that change their goal within an episode on purpose).
    quiet = VecGoalCurriculum(DummyVecEnv([lambda: FetchIdiomEnv(copy=True)]), n_candidates=8, check_goals=False)
    sac(quiet).learn(60)
    assert quiet.goals_checked == 0


def test_a_reward_that_ignores_the_goal_set_is_caught():
    class StaleReward(FetchIdiomEnv):
        def step(self, action):
            obs, _, terminated, truncated, info = super().step(action)
            return obs, float(self.compute_reward(self.position, self._goal, {})), terminated, truncated, info

    # Seeded, so that the chosen goal is the same on every run and far from the start (the ball at 0).
    env = VecGoalCurriculum(make_vec_env(StaleReward, n_envs=1, seed=0, vec_env_cls=DummyVecEnv), n_candidates=8)
    obs = env.reset()
    goal = obs["desired_goal"][0].copy()
    assert np.linalg.norm(goal) > 0.2
    # Its reward reads a stale copy (reached where the ball is); its observation shows the goal.
    env.venv.envs[0].unwrapped._goal = obs["achieved_goal"][0].copy()
    with pytest.raises(
        RuntimeError,
        match=r"its observation shows the goal, but its reward was 0 where compute_reward "
        r"for the goal gives -1",
    ):
        env.step(np.zeros((1, 2)))


class BatchOnlyReward(FetchIdiomEnv):
    """compute_reward written for HER's batches alone: one goal fails."""

    def compute_reward(self, achieved, desired, info):
        if np.ndim(achieved) != 2:
            raise KeyError("needs a batch")
        return super().compute_reward(achieved, desired, info)

    def step(self, action):
        self.position = np.clip(self.position + 0.1 * np.asarray(action), -1.0, 1.0)
        self.t += 1
        reward = float(self.compute_reward(self.position[None], self._target()[None], [{}])[0])
        return self._obs(), reward, reward == 0.0, self.t >= self.max_episode_steps, {"is_success": reward == 0.0}


class NoReward(FetchIdiomEnv):
    """Its steps reward as FetchIdiomEnv's; its compute_reward fails whatever it is given."""

    def compute_reward(self, achieved, desired, info):
        # Its own steps pass {}; the goal check passes the step's info (is_success in it), or an array of them.
        if not (isinstance(info, dict) and info == {}):
            raise KeyError("no reward here")
        return super().compute_reward(achieved, desired, info)


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_the_goal_check_takes_a_compute_reward_of_one_goal_or_a_batch(vec_env_cls):
    kwargs = {} if vec_env_cls is DummyVecEnv else {"wrapper_class": CurriculumGoalWrapper}
    env = VecGoalCurriculum(make_vec_env(BatchOnlyReward, n_envs=2, vec_env_cls=vec_env_cls, **kwargs), n_candidates=8)
    try:
        env.reset()
        for _ in range(45):
            env.step(np.zeros((2, 2), dtype=np.float32))
        assert env.goals_checked == 6  # 2 envs x their first 3 episodes, checked through the batch of one
    finally:
        env.close()
    # A compute_reward that takes neither is named, with the way out; the worker survives under the wrapper.
    broken = VecGoalCurriculum(make_vec_env(NoReward, n_envs=1, vec_env_cls=vec_env_cls, **kwargs), n_candidates=8)
    try:
        broken.reset()
        with pytest.raises(
            ValueError,
            match=r"goal check .* compute_reward for one goal, which raised KeyError: 'no reward "
            r"here', and for a batch of one.*check_goals=False",
        ):
            broken.step(np.zeros((1, 2), dtype=np.float32))
    finally:
        broken.close()


def test_training_waits_for_the_first_episode_of_an_env_without_a_time_limit():
    # 150-step episodes, no spec time limit, learning_starts 50: HER alone would fail at its first sample.
    env = VecGoalCurriculum(DummyVecEnv([lambda: FetchIdiomEnv(max_episode_steps=150)]), n_candidates=8)
    model = sac(env)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(260, callback=VDSCallback())
    waits = [w for w in caught if "No episode has ended" in str(w.message)]
    assert len(waits) == 1 and "--max-episode-steps" in str(waits[0].message)
    assert model.learning_starts >= 149 and model._n_updates > 0


def test_dense_reward_probe_lists_rewards_in_the_probes_order():
    class Dense(FetchIdiomEnv):
        def compute_reward(self, achieved, desired, info):
            return -np.linalg.norm(np.asarray(achieved) - np.asarray(desired), axis=-1)

    env = Dense()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"gave \[0\.0, -0\.0001, -0\.001, -0\.01, -0\.03, -0\.1\] from the goal outwards"):
        reward_convention(env)

    class DenseBits(BitFlippingEnv):
        def compute_reward(self, achieved, desired, info):
            return -np.abs(np.asarray(achieved, float) - np.asarray(desired, float)).sum(axis=-1)

    # Bit goals have no direction to step along: the probes are the goal, then other goals of the space.
    probes = r"gave \[0\.0, -2\.0, -3\.0, -4\.0, -1\.0\] at the goal, then at other goals of its space\): "
    with pytest.raises(ValueError, match=probes):
        reward_convention(DenseBits(n_bits=N_BITS, continuous=True))


# highway-env's parking-v0 ----------------------------------------------------------------------------------


def parking(**kwargs) -> gym.Env:
    return gym.make("parking-v0", max_episode_steps=kwargs.pop("max_episode_steps", 50), **kwargs)


def test_parking_candidates_are_free_spots_and_goals_are_set_in_the_landmark():
    env = parking()
    env.reset(seed=0)
    source = GoalSource(env)
    goals = source.sample(200, np.random.default_rng(0))
    unwrapped = env.unwrapped
    spots = len(unwrapped.road.network.lanes_dict()) - len(unwrapped.road.vehicles)
    assert len(np.unique(goals.round(6), axis=0)) == spots  # every free spot, none other
    np.testing.assert_array_equal(goals[:, 2:4], 0.0)  # at rest
    np.testing.assert_allclose(np.hypot(goals[:, 4], goals[:, 5]), 1.0)
    own = unwrapped.observation_type.observe()["desired_goal"]
    assert any(np.allclose(own, goal) for goal in goals)  # the env's own goal is one of its distribution's
    source.set_goal(goals[0])
    obs, reward, *_ = env.step(np.zeros(2))
    np.testing.assert_allclose(obs["desired_goal"], goals[0], atol=1e-12)
    assert reward == pytest.approx(float(unwrapped.compute_reward(obs["achieved_goal"], goals[0], {})))


def test_her_kwargs_on_dense_rewards_names_its_own_fix():
    from sb3_vds import her_kwargs

    env = parking()
    with pytest.raises(ValueError, match=r"her_kwargs\(\.\.\., clip_return=False\)"):
        her_kwargs("sac", env=env)
    assert her_kwargs("sac", env=env, clip_return=False)["policy_kwargs"]["return_range"] is None
    # SB3's example is SAC's: without action noise a deterministic policy would not explore.
    assert her_kwargs("tqc", config="sb3-her-example")["gamma"] == 0.95
    with pytest.raises(ValueError, match="TD3's deterministic policy would not explore"):
        her_kwargs("td3", config="sb3-her-example")


def test_parking_goal_map_makes_achieved_goals_goals_the_env_shows():
    env = parking()
    env.reset(seed=0)
    achieved = np.array([[0.1, -0.05, 0.4, -0.2, 0.6, 0.6]])
    mapped = builtin_goal_map(env)(achieved)
    np.testing.assert_allclose(mapped, [[0.1, -0.05, 0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]])
    for goal, shown in ((mapped[0], True), (achieved[0], False)):
        GoalSource(env).set_goal(goal)
        obs, *_ = env.step(np.zeros(2))
        assert np.allclose(obs["desired_goal"], goal) == shown  # an unmapped goal's velocity is not representable


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_parking_trains_with_vds_and_omega_through_the_two_lines(vec_env_cls):
    kwargs = dict(vec_env_cls=vec_env_cls, wrapper_class=CurriculumGoalWrapper if vec_env_cls is SubprocVecEnv else None)
    for callback in (VDSCallback(clip_return=False), MEGACallback(omega=True, step_reward=-0.5)):
        env = VecGoalCurriculum(make_vec_env(parking, n_envs=2, seed=0, **kwargs), n_candidates=16)
        try:
            model = SAC(
                "MultiInputPolicy",
                env,
                replay_buffer_class=HerReplayBuffer,
                learning_starts=100,
                seed=0,
                buffer_size=2_000,
                batch_size=64,
                policy_kwargs=dict(net_arch=[32]),
            )
            model.learn(300, callback=callback)
            assert env.goals_checked >= 6 and len(env.chosen_goals) >= 2 * 300 // (2 * 50)
        finally:
            env.close()


def test_parking_dense_rewards_need_step_reward_for_mega():
    env = VecGoalCurriculum(DummyVecEnv([parking]))
    with pytest.raises(ValueError, match=r"neither sparse .*Pass MEGACallback\(step_reward=r\)"):
        SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, seed=0, buffer_size=1_000).learn(
            10, callback=MEGACallback()
        )


def test_parking_by_command_alone(tmp_path, capsys):
    command = [
        sys.executable,
        "-m",
        "sb3_vds.train",
        "--env",
        "parking-v0",
        "--gym-packages",
        "highway_env",
        "--algo",
        "sac",
        "--curriculum",
        "vds",
        "--timesteps",
        "150",
        "--eval-freq",
        "150",
        "--eval-episodes",
        "1",
        "--overwrite",
        "--log-dir",
        str(tmp_path / "run"),
    ]
    quiet = {**os.environ, "OMP_NUM_THREADS": "1"}
    # The refusals in this process (the CLI's own main: argparse's exit 2 and message), the runs in their own.
    assert "--max-episode-steps T" in cli_refusal(command[3:], capsys)
    assert "--clip-return false" in cli_refusal([*command[3:], "--max-episode-steps", "50"], capsys)
    # Trained with SB3's HER example settings (one gradient step per env step: quicker than the default's cycles).
    fixed = [*command, "--max-episode-steps", "50", "--clip-return", "false", "--config", "sb3-her-example"]
    done = subprocess.run(fixed, capture_output=True, text=True, env=quiet)
    assert done.returncode == 0, done.stderr
    run = (tmp_path / "run" / "run.json").read_text()
    assert '"method": "sac+her+vds[sb3-her-example,clip-return=false]"' in run and '"max_episode_steps": 50' in run
    omega = [*fixed, "--curriculum", "omega"]
    assert "Pass MEGACallback(step_reward=r)" in cli_refusal(omega[3:], capsys)
    done = subprocess.run([*omega, "--step-reward", "-0.5"], capture_output=True, text=True, env=quiet)
    assert done.returncode == 0, done.stderr
    run = (tmp_path / "run" / "run.json").read_text()
    assert '"method": "sac+her+omega[sb3-her-example,step-reward=-0.5,clip-return=false]"' in run


def zoo_parking_command(conf: str, out: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "sac",
        "--env",
        "parking-v0",
        "--gym-packages",
        "highway_env",
        "sb3_vds",
        "--conf-file",
        conf,
        "-n",
        "120",
        "--eval-freq",
        "-1",
        "--num-threads",
        "1",
        "-f",
        out,
        "--seed",
        "0",
        *TINY_ZOO,
    ]


def test_omega_on_parking_in_the_zoo_is_refused_in_one_line_and_runs_from_a_conf_module_of_ones_own(tmp_path):
    quiet = {**os.environ, "OMP_NUM_THREADS": "1"}
    refused = subprocess.run(
        [*zoo_parking_command("sb3_vds.zoo.omega", str(tmp_path)), "--env-kwargs", "max_episode_steps:50"],
        capture_output=True,
        text=True,
        env=quiet,
    )
    assert refused.returncode == 1 and "Traceback" not in refused.stderr, refused.stderr[-3000:]
    assert "sb3_vds.zoo: parking-v0's rewards are dense" in refused.stderr
    assert 'zoo_hyperparams("sac", ["parking-v0"], "omega", max_episode_steps=T, step_reward=r)' in refused.stderr
    (tmp_path / "parking_omega.py").write_text(
        "import sb3_vds.zoo\n"
        'hyperparams = sb3_vds.zoo.zoo_hyperparams("sac", ["parking-v0"], "omega", max_episode_steps=50, step_reward=-0.5)\n'
    )
    done = subprocess.run(
        [*zoo_parking_command("parking_omega", str(tmp_path / "logs")), "--env-kwargs", "max_episode_steps:50"],
        capture_output=True,
        text=True,
        env={**quiet, "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])},
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (config,) = (tmp_path / "logs").glob("sac/parking-v0_*/parking-v0/config.yml")
    assert "step_reward: -0.5" in config.read_text() and "omega: true" in config.read_text()


def test_parking_in_the_zoo_by_command_alone(tmp_path):
    command = zoo_parking_command("sb3_vds.zoo", str(tmp_path))
    quiet = {**os.environ, "OMP_NUM_THREADS": "1"}
    missing = subprocess.run(command, capture_output=True, text=True, env=quiet)
    assert missing.returncode == 1 and "sb3_vds.zoo: parking-v0 has no max_episode_steps" in missing.stderr
    assert "--env-kwargs max_episode_steps:T for the zoo" in missing.stderr and "Traceback" not in missing.stderr
    done = subprocess.run([*command, "--env-kwargs", "max_episode_steps:50"], capture_output=True, text=True, env=quiet)
    assert done.returncode == 0, done.stderr[-3000:]
    entries = sb3_vds.zoo.zoo_hyperparams("sac", ["parking-v0"], max_episode_steps=50)
    entry = entries["parking-v0"]
    assert entry["policy_kwargs"]["return_range"] is None  # dense rewards: no clip, the policy's nor VDS's
    assert entry["callback"][0]["sb3_vds.VDSCallback"]["clip_return"] is False
    # Parking's unclipped ensemble is parking's alone: the sparse envs of the same conf keep their clip.
    assert "clip_return" not in entries["MazeA-v0"]["callback"][0]["sb3_vds.VDSCallback"]
    assert entries["MazeA-v0"]["callback"] is not entries["FetchPush-v4"]["callback"]
