"""Each private attribute of Stable-Baselines3 that sb3_vds reads (sb3_vds.common.sb3_internals), checked against
SB3 itself, and the version check that warns where another SB3 minor version is installed."""

import warnings

import numpy as np
import pytest
import stable_baselines3
from conftest import tiny_ddpg_her
from stable_baselines3 import DDPG
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_vds import VecGoalCurriculum
from sb3_vds.common import sb3_internals


@pytest.fixture(scope="module")
def trained():
    env = VecNormalize(VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0)), norm_obs=False, norm_reward=True)
    model = DDPG(env=env, seed=0, **tiny_ddpg_her())
    model.learn(300)
    return model


def test_the_tested_sb3_is_installed_and_another_one_warns_once(monkeypatch):
    assert sb3_internals.check_sb3_version() is True, stable_baselines3.__version__
    monkeypatch.setattr(sb3_internals, "_warned", False)
    with pytest.warns(UserWarning, match=r"private attributes of stable-baselines3 as 2\.9 has them; this is 3\.0\.0"):
        assert sb3_internals.check_sb3_version("3.0.0") is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # warned once only: a second warning would raise here
        assert sb3_internals.check_sb3_version("2.10.1") is False


def test_last_observations_are_what_the_policy_acts_on_next(trained):
    last, original = sb3_internals.last_observations(trained)
    # Under VecNormalize, SB3 keeps the normalised and the original observation of the last step.
    assert set(last) == set(original) == {"observation", "achieved_goal", "desired_goal"}
    assert last["desired_goal"].shape == (2, 2)


def test_gradient_steps_and_the_vecnormalize_wrapper(trained):
    # From step 100, a rollout every 100 env steps, 4 gradient steps each: after 300 steps, 2 training phases.
    assert sb3_internals.gradient_steps_done(trained) == 8
    assert isinstance(sb3_internals.vec_normalize_env(trained), VecNormalize)


def test_samples_of_the_replay_buffers(trained):
    buffer = trained.replay_buffer
    rows = np.array([0, 1, 2])
    real = sb3_internals.real_samples(buffer, rows, np.zeros(3, dtype=int), None)()
    np.testing.assert_allclose(real.observations["observation"].numpy(), buffer.observations["observation"][rows, 0])
    assert sb3_internals.current_episode_starts(buffer).shape == (2,)
    assert sb3_internals.current_episode_starts(object()) is None
    plain = DictReplayBuffer(10, trained.observation_space, trained.action_space, n_envs=1)
    obs = {key: np.ones((1, 2), dtype=np.float32) for key in ("observation", "achieved_goal", "desired_goal")}
    plain.add(obs, obs, np.zeros((1, 2)), np.zeros(1), np.zeros(1), [{}])
    samples = sb3_internals.dict_samples(plain, np.array([0]), None)
    assert samples.observations["desired_goal"].shape == (1, 2)
    with pytest.raises(RuntimeError, match=r"no HerReplayBuffer\._get_real_samples"):
        sb3_internals.real_samples(plain, rows, rows, None)  # type: ignore[arg-type]
