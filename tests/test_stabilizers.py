import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import polyak_update

import sb3_vds  # noqa: F401
from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.common.normalization import NormalizedCombinedExtractor, ObsNormalizer, RunningMeanStd
from sb3_vds.her.policies import HerSACPolicy, HerTD3Policy
from sb3_vds.her.presets import CYCLE_EQUIVALENT_TAU, her_kwargs, her_original_kwargs, paper_n_envs, sb3_plain_kwargs


def small_paper_kwargs(algo="ddpg"):
    kwargs = her_original_kwargs(algo)
    kwargs["policy_kwargs"]["net_arch"] = [16, 16]
    kwargs.update(buffer_size=5_000, batch_size=32, gradient_steps=4)
    return kwargs


def make_model(algo=DDPG, name="ddpg", **overrides):
    env = VecGoalCurriculum(make_vec_env("MazeB-v0", n_envs=2, seed=0))
    kwargs = small_paper_kwargs(name)
    kwargs.update(overrides)
    return algo(env=env, seed=0, **kwargs)


def test_running_mean_std_matches_numpy_and_floors_std():
    stats = RunningMeanStd(3, eps=0.01)
    rng = np.random.default_rng(0)
    data = rng.normal([1.0, -2.0, 0.0], [2.0, 0.5, 0.0], size=(500, 3))
    for chunk in np.split(data, 5):
        stats.update(th.as_tensor(chunk))
    np.testing.assert_allclose(stats.mean.numpy(), data.mean(axis=0), rtol=1e-5, atol=1e-6)
    # The third column is constant: its std is floored at eps.
    np.testing.assert_allclose(stats.std.numpy(), [data[:, 0].std(), data[:, 1].std(), 0.01], rtol=1e-5)
    assert float(stats.count) == 500


def test_normalizer_clips_raw_and_normalised_values():
    import gymnasium as gym

    box = gym.spaces.Box(-np.inf, np.inf, (2,))
    space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
    normalizer = ObsNormalizer(space)
    batch = {key: th.tensor([[0.0, 1.0], [2.0, 3.0]]) for key in space.spaces}
    normalizer.update(batch)
    stats = normalizer.stats["observation"]
    np.testing.assert_allclose(stats.mean.numpy(), [1.0, 2.0])
    np.testing.assert_allclose(stats.std.numpy(), [1.0, 1.0])
    out = normalizer.normalize("observation", th.tensor([[1.5, 2.0], [1e6, -3.0]]))
    # (1.5 - 1) / 1 = 0.5; 1e6 is clipped to 200 first, then (200 - 1) / 1 clipped to 5; (-3 - 2) = -5.
    np.testing.assert_allclose(out.numpy(), [[0.5, 0.0], [5.0, -5.0]])
    # Raw values beyond +-200 enter the statistics clipped.
    normalizer.update({key: th.tensor([[1e9, 0.0]]) for key in space.spaces})
    assert float(normalizer.stats["observation"].total[0]) == pytest.approx(2.0 + 200.0)
    extractor = NormalizedCombinedExtractor(space, normalizer)
    assert extractor.features_dim == 6
    assert extractor(batch).shape == (2, 6)


def test_statistics_are_shared_and_updated_on_training_batches_only():
    model = make_model()
    policy = model.policy
    normalizer = policy.obs_normalizer
    assert normalizer is not None
    for network in (policy.actor, policy.actor_target, policy.critic, policy.critic_target):
        assert network.features_extractor.normalizer is normalizer
    # Acting (rollouts, evaluation) does not update the statistics.
    obs = model.get_env().reset()
    model.predict(obs, deterministic=True)
    assert float(normalizer.stats["observation"].count) == 0
    model.learn(300)
    # One update of batch_size per gradient step: 3 training phases (learning_starts = T) x 4 steps x 32.
    assert float(normalizer.stats["observation"].count) == model._n_updates * 32 == 12 * 32
    # The goal statistics come from the same (HER-relabelled) training batches: as many goals, moved off the zeros
    # they start at, and with a spread (the maze's positions).
    goals = normalizer.stats["desired_goal"]
    assert float(goals.count) == 12 * 32
    assert np.all(goals.mean.numpy() != 0) and np.all(np.abs(goals.mean.numpy()) < 1)
    assert np.all(goals.std.numpy() != 1) and np.all(goals.std.numpy() > 0.03)


def test_action_l2_changes_the_actor_gradient_as_computed_by_hand():
    results = {}
    for coef in (0.0, 1.0, 3.0):
        model = make_model(policy_kwargs=dict(net_arch=[8], normalize=False, action_l2=coef))
        actor = model.policy.actor
        obs = {key: th.full((5, 2), 0.3) for key in ("observation", "achieved_goal", "desired_goal")}
        actor.zero_grad()
        actions = actor(obs)
        (-actions.sum()).backward()  # any loss through the actor output
        results[coef] = (actions.detach(), [p.grad.clone() for p in actor.parameters()])
    actions0, grads0 = results[0.0]
    for coef in (1.0, 3.0):
        actions, grads = results[coef]
        th.testing.assert_close(actions, actions0)  # same seed, same network
        # Expected: gradient of -sum(a) + coef * mean(a^2), computed by autograd on a penalty-free copy.
        model = make_model(policy_kwargs=dict(net_arch=[8], normalize=False, action_l2=0.0))
        actor = model.policy.actor
        actor.zero_grad()
        a = actor(obs)
        (-a.sum() + coef * (a**2).mean()).backward()
        for got, expected in zip(grads, [p.grad for p in actor.parameters()], strict=True):
            th.testing.assert_close(got, expected)
        assert any(not th.allclose(g, g0) for g, g0 in zip(grads, grads0, strict=True))


def test_action_l2_keeps_no_actor_output_alive():
    # 0.5.6 closed its gradient hook over the output it was registered on: a cycle through C++ that the collector
    # cannot break, so every actor update's output and graph stayed in memory (RSS rose through a run).
    import gc
    import weakref

    model = make_model(policy_kwargs=dict(net_arch=[8], normalize=False, action_l2=1.0))
    actor = model.policy.actor
    obs = {key: th.full((5, 2), 0.3) for key in ("observation", "achieved_goal", "desired_goal")}
    outputs = []
    for _ in range(3):
        actions = actor(obs)
        (-actions.sum()).backward()
        outputs.append(weakref.ref(actions))
        del actions
    gc.collect()
    assert [ref() for ref in outputs] == [None, None, None]


def test_action_l2_for_sac_acts_on_the_squashed_mean():
    env = VecGoalCurriculum(make_vec_env("MazeB-v0", n_envs=1, seed=0))
    kwargs = dict(policy_kwargs=dict(net_arch=[8], normalize=False, action_l2=2.0), seed=0, learning_starts=50)
    grads = []
    for l2 in (2.0, 0.0):
        kwargs["policy_kwargs"]["action_l2"] = l2
        model = SAC(HerSACPolicy, env, **kwargs)
        actor = model.policy.actor
        obs = {key: th.full((4, 2), 0.1) for key in ("observation", "achieved_goal", "desired_goal")}
        actor.zero_grad()
        mean = actor.mu(actor.latent_pi(actor.extract_features(obs, actor.features_extractor)))
        loss = mean.sum() if l2 else mean.sum() + 2.0 * (th.tanh(mean) ** 2).mean()
        loss.backward()
        grads.append([p.grad.clone() for p in actor.mu.parameters()])
    for with_hook, by_hand in zip(*grads, strict=True):
        th.testing.assert_close(with_hook, by_hand)


def test_random_action_share_is_eps_within_binomial_bound():
    model = make_model(policy_kwargs=dict(net_arch=[8], exploration_eps=0.3, exploration_sigma=0.0))
    policy = model.policy
    n = 20_000
    obs = {key: th.zeros(n, 2) for key in ("observation", "achieved_goal", "desired_goal")}
    th.manual_seed(0)
    with th.no_grad():
        explored = policy._predict(obs, deterministic=False)
        greedy = policy._predict(obs, deterministic=True)
    random_rows = (explored != greedy).any(dim=1).float()
    share = float(random_rows.mean())
    # Binomial(20000, 0.3): sd = 0.0032; 5 sd bound.
    assert abs(share - 0.3) < 5 * np.sqrt(0.3 * 0.7 / n)
    # Random actions are uniform over [-1, 1].
    randoms = explored[random_rows.bool()]
    assert randoms.min() < -0.95 and randoms.max() > 0.95 and abs(float(randoms.mean())) < 0.05
    # Gaussian noise of 0.2 on the others, clipped to the range.
    model = make_model(policy_kwargs=dict(net_arch=[8], exploration_eps=0.0, exploration_sigma=0.2))
    with th.no_grad():
        noise = model.policy._predict(obs, deterministic=False) - model.policy._predict(obs, deterministic=True)
    assert float(noise.std()) == pytest.approx(0.2, rel=0.05)


def test_return_range_clip_and_cycle_equivalent_polyak():
    model = make_model()
    low, high = model.policy.return_range
    assert low == pytest.approx(-50.0) and high == 0.0
    obs = {key: th.zeros(3, 2) for key in ("observation", "achieved_goal", "desired_goal")}
    with th.no_grad():
        for network in (model.critic, model.critic_target):
            network.q_networks[0][-1].bias.fill_(-1000.0)
        q_target = model.critic_target(obs, th.zeros(3, 2))[0]
        q_online = model.critic(obs, th.zeros(3, 2))[0]
    assert th.all(q_target >= low) and th.all(q_target <= high)
    assert th.all(q_online < low)  # the online critic is not clipped (its gradient must flow)
    # 40 SB3 Polyak updates with tau = 1 - 0.95^(1/40) equal one 0.95 update per cycle (online fixed).
    assert model.tau == pytest.approx(CYCLE_EQUIVALENT_TAU)
    target, online = [th.zeros(4)], [th.ones(4)]
    for _ in range(40):
        polyak_update(online, target, model.tau)
    th.testing.assert_close(target[0], th.full((4,), 0.05))


def test_save_load_restores_statistics(tmp_path):
    model = make_model()
    model.learn(300)
    model.save(tmp_path / "model")
    loaded = DDPG.load(tmp_path / "model", env=model.get_env())
    for key in ("observation", "desired_goal"):
        a, b = model.policy.obs_normalizer.stats[key], loaded.policy.obs_normalizer.stats[key]
        th.testing.assert_close(a.mean, b.mean)
        th.testing.assert_close(a.std, b.std)
        assert float(a.count) == float(b.count) > 0
    assert loaded.policy.obs_normalizer is loaded.policy.critic_target.features_extractor.normalizer
    obs = model.get_env().reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    # A policy saved alone loads too.
    model.policy.save(tmp_path / "policy")
    policy = HerTD3Policy.load(tmp_path / "policy")
    assert policy.action_l2 == 1.0 and policy.exploration_eps == 0.3


@pytest.mark.parametrize("name", ["ddpg", "td3", "sac", "tqc"])
def test_paper_preset_trains_with_every_algorithm(name):
    from sb3_contrib import TQC

    algo = {"ddpg": DDPG, "td3": TD3, "sac": SAC, "tqc": TQC}[name]
    model = make_model(algo, name)
    callback = VDSCallback(ensemble_size=2, n_candidates=16, hidden_sizes=(8,), batch_size=8, normalizer="policy")
    model.learn(300, callback=callback)
    assert model.policy.obs_normalizer is not None
    assert isinstance(model.replay_buffer, HerReplayBuffer)
    # With normalizer="policy" the VDS ensemble sees the policy's normalised features: each key (mean/std of the
    # shared statistics, which have seen data by now), in the observation space's key order.
    assert callback.ensemble.policy[0] is model.policy
    normalizer = model.policy.obs_normalizer
    obs = {key: th.rand(5, *space.shape) * 2 - 1 for key, space in model.observation_space.spaces.items()}
    expected = th.cat(
        [((obs[key] - normalizer.stats[key].mean) / normalizer.stats[key].std).clamp(-5, 5) for key in obs], dim=1
    )
    features = callback.ensemble.features(obs)
    th.testing.assert_close(features, expected)
    assert not th.allclose(features, th.cat(list(obs.values()), dim=1))


def test_presets_spell_out_the_original_settings():
    kwargs = her_original_kwargs("ddpg", max_episode_steps=50)
    assert kwargs["gamma"] == pytest.approx(0.98)
    assert kwargs["batch_size"] == 256 and kwargs["buffer_size"] == 1_000_000 and kwargs["learning_rate"] == 1e-3
    assert kwargs["train_freq"] == (50, "step") and kwargs["gradient_steps"] == 40
    assert kwargs["replay_buffer_kwargs"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}
    assert kwargs["policy_kwargs"]["net_arch"] == [256, 256, 256]
    assert kwargs["policy_kwargs"]["action_l2"] == 1.0
    assert her_original_kwargs("sac")["batch_size"] == 1000
    # Appendix D: the original HER's 2 envs for DDPG, "a single environment" for SAC.
    assert [paper_n_envs(algo) for algo in ("ddpg", "td3", "sac", "tqc")] == [2, 2, 1, 1]
    assert "replay_buffer_class" not in her_original_kwargs("ddpg", her=False)
    assert sb3_plain_kwargs("ddpg")["tau"] == 0.05
    # Plain SB3's DDPG noise takes the action dimension from the env; SAC has no noise to size.
    fetch = make_vec_env("FetchPush-v4")
    assert her_kwargs("ddpg", config="sb3", env=fetch)["action_noise"]._mu.shape == (4,)
    assert "action_noise" not in her_kwargs("sac", config="sb3")
    with pytest.raises(ValueError, match=r"needs n_actions \(the action dimension\) or env="):
        her_kwargs("td3", config="sb3")
    for preset in (her_original_kwargs, paper_n_envs):
        with pytest.raises(ValueError, match="Unsupported algorithm"):
            preset("ppo")
    for preset in (her_original_kwargs, sb3_plain_kwargs):
        with pytest.raises(ValueError, match="episode length T of at least 2"):
            preset("ddpg", max_episode_steps=0)


def test_normalising_policy_refuses_another_features_extractor():
    from stable_baselines3.common.torch_layers import CombinedExtractor

    kwargs = small_paper_kwargs("ddpg")
    kwargs["policy_kwargs"]["features_extractor_class"] = CombinedExtractor
    with pytest.raises(ValueError, match="pass normalize=False to use it"):
        make_model(**kwargs)
    kwargs["policy_kwargs"]["normalize"] = False
    assert isinstance(make_model(**kwargs).policy.actor.features_extractor, CombinedExtractor)
