import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from torch import nn

import sb3_vds  # noqa: F401
from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.common.buffers import draw_ensemble_batches, grow_replay_buffer, sample_ensemble_batch
from sb3_vds.curricula.base import GoalChoice, UniformCurriculum, WeightedCurriculum
from sb3_vds.curricula.vds.curriculum import DISAGREEMENT_FUNCTIONS, VDSCurriculum
from sb3_vds.curricula.vds.ensemble import BatchedMLP, QEnsemble, actor_dtype
from sb3_vds.tools.machine import cpu_bfloat16


def tiny():
    """Tiny budgets and nets, as in SB3's tests (a fresh dict: SB3 adds keys to policy_kwargs)."""
    return dict(
        policy="MultiInputPolicy",
        policy_kwargs=dict(net_arch=[16, 16]),
        learning_starts=100,
        batch_size=32,
        train_freq=(50, "step"),
        gradient_steps=4,
        buffer_size=5_000,
    )


TINY_VDS = dict(ensemble_size=3, n_candidates=64, hidden_sizes=(16,), batch_size=16, updates_per_step=1.0)


class FixedWeights(WeightedCurriculum):
    """A curriculum with given weights, to test the weighted draw itself."""

    def __init__(self, weights, n_candidates=None):
        super().__init__(n_candidates or np.shape(weights)[-1])
        self.fixed = np.asarray(weights, dtype=float)

    def weights(self, choice, candidates, stats):
        return np.broadcast_to(self.fixed, candidates.shape[:2])


def choice_of(obs):
    """The GoalChoice of envs starting with the observations ``obs``."""
    return GoalChoice(obs, np.array(obs["desired_goal"]), np.arange(len(obs["desired_goal"])))


def make_curriculum(n_envs=2, vec_env_cls=DummyVecEnv, env_id="MazeA-v0", seed=0, **kwargs):
    return VecGoalCurriculum(make_vec_env(env_id, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls), **kwargs)


# The weighted draw ------------------------------------------------------------------------------------


def test_choice_frequencies_match_probabilities():
    weights = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 10.0])
    sampler = FixedWeights(weights)
    candidates = np.zeros((4000, len(weights), 2))
    obs = {"observation": np.zeros((4000, 2)), "achieved_goal": np.zeros((4000, 2)), "desired_goal": np.zeros((4000, 2))}
    rng = np.random.default_rng(0)
    counts = np.zeros(len(weights))
    for _ in range(5):
        selection = sampler.select(choice_of(obs), candidates, rng)
        np.add.at(counts, selection.chosen, 1)
    expected = weights / weights.sum() * counts.sum()
    assert counts[0] == 0
    chi2 = np.sum((counts[1:] - expected[1:]) ** 2 / expected[1:])
    # 4 degrees of freedom: P(chi2 > 18.5) < 0.001.
    assert chi2 < 18.5
    assert 0 < selection.stats["p_entropy"] < 1


def test_uniform_fallback_when_weights_are_degenerate():
    obs = {"observation": np.zeros((2, 2)), "achieved_goal": np.zeros((2, 2)), "desired_goal": np.zeros((2, 2))}
    for bad in ([0.0, 0.0, 0.0], [np.nan, 1.0, 1.0], [np.inf, 1.0, 1.0]):
        sampler = FixedWeights(bad)
        with pytest.warns(RuntimeWarning, match="uniformly"):
            probs = sampler.probabilities(choice_of(obs), np.zeros((2, 3, 2)), {})
        np.testing.assert_allclose(probs, 1 / 3)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # warned once only
            sampler.probabilities(choice_of(obs), np.zeros((2, 3, 2)), {})
    # Only the degenerate row falls back: the other env keeps its own weights.
    with pytest.warns(RuntimeWarning, match="uniformly"):
        probs = FixedWeights([[0.0, 0.0, 0.0], [1.0, 3.0, 0.0]]).probabilities(choice_of(obs), np.zeros((2, 3, 2)), {})
    np.testing.assert_allclose(probs, [[1 / 3, 1 / 3, 1 / 3], [0.25, 0.75, 0.0]])


def test_uniform_sampler_is_the_env_distribution():
    env = make_curriculum(n_envs=1)
    assert isinstance(env.curriculum, UniformCurriculum) and not env.curriculum.deferred
    env.seed(0)
    goals = []
    env.reset()
    for _ in range(400 * 50):
        obs, _, dones, _ = env.step(np.zeros((1, 2), dtype=np.float32))
        if dones[0]:
            goals.append(obs["desired_goal"][0])
    maze = env.envs[0].unwrapped
    cells = np.floor((np.array(goals) + 1) / 2 * 13).astype(int)
    # Every free cell has probability 1/100 in MazeA: 400 draws spread over many cells, all free.
    assert np.all(maze.free_mask[cells[:, 0], cells[:, 1]])
    assert len({tuple(c) for c in cells}) > 80


# Goal injection ---------------------------------------------------------------------------------------


class RecordedWeights(FixedWeights):
    """FixedWeights that remembers the index it chose for every starting env."""

    def __init__(self, weights):
        super().__init__(weights)
        self.chosen = []

    def select(self, choice, candidates, rng):
        selection = super().select(choice, candidates, rng)
        self.chosen.extend(selection.chosen.tolist())
        return selection


def _check_injection(env, steps=600):
    """Run random actions through many auto-resets and check every consistency the wrapper promises."""
    env.use(curriculum := RecordedWeights(np.linspace(0.0, 1.0, env.n_candidates)))
    env.seed(3)
    obs = env.reset()
    rng = np.random.default_rng(0)
    goals = [obs["desired_goal"].copy()]
    internal = np.array(env.get_attr("goal"), dtype=np.float32)
    np.testing.assert_array_equal(internal, obs["desired_goal"])
    n_resets = 0
    for _ in range(steps):
        current_goal = obs["desired_goal"].copy()
        obs, rewards, dones, infos = env.step(rng.uniform(-1, 1, size=(env.num_envs, 2)).astype(np.float32))
        internal = np.array(env.get_attr("goal"), dtype=np.float32)
        np.testing.assert_array_equal(internal, obs["desired_goal"])
        for i in range(env.num_envs):
            if dones[i]:
                n_resets += 1
                terminal = infos[i]["terminal_observation"]
                np.testing.assert_array_equal(terminal["desired_goal"], current_goal[i])
                expected = env.env_method("compute_reward", terminal["achieved_goal"], current_goal[i], None, indices=[i])[0]
                assert rewards[i] == expected
                assert infos[i]["is_success"] == expected + 1
            else:
                np.testing.assert_array_equal(obs["desired_goal"][i], current_goal[i])
                expected = env.env_method(
                    "compute_reward", obs["achieved_goal"][i], obs["desired_goal"][i], None, indices=[i]
                )[0]
                assert rewards[i] == expected
                assert infos[i]["is_success"] == expected + 1
        goals.append(obs["desired_goal"].copy())
    assert n_resets >= steps // 50 * env.num_envs - env.num_envs
    # The draws through the wrapper follow the weights i / (N - 1): never candidate 0, and a mean index of
    # sum(i^2) / sum(i) = 10.3 for N = 16 (uniform: 7.5; the mean of 26 draws has an SD of 0.7).
    assert len(curriculum.chosen) == n_resets + env.num_envs and 0 not in curriculum.chosen
    assert np.mean(curriculum.chosen) > 9.0
    return np.array(goals)


def test_goal_injection_dummy_and_subproc_agree():
    dummy = make_curriculum(n_envs=2, n_candidates=16)
    goals_dummy = _check_injection(dummy)
    subproc = make_curriculum(n_envs=2, vec_env_cls=SubprocVecEnv, n_candidates=16)
    try:
        goals_subproc = _check_injection(subproc)
    finally:
        subproc.close()
    # Same seed, same goal sequence, whatever the vec env.
    np.testing.assert_array_equal(goals_dummy, goals_subproc)
    # Goals change from episode to episode: 600 steps of 2 envs give 26 goals, 2 at the reset, 24 at auto-resets.
    assert len({tuple(g) for g in goals_dummy.reshape(-1, 2)}) > 20


class LastCandidate(WeightedCurriculum):
    """Weight 1 on the last candidate; remembers what it was shown."""

    def __init__(self, n_candidates):
        super().__init__(n_candidates)
        self.shown = []

    def weights(self, choice, candidates, stats):
        self.shown.append(candidates.copy())
        weights = np.zeros(candidates.shape[:2])
        weights[:, -1] = 1.0
        return weights


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_each_new_episode_gets_the_sampled_candidate(vec_env_cls):
    env = make_curriculum(n_envs=2, vec_env_cls=vec_env_cls, n_candidates=16)
    try:
        env.use(sampler := LastCandidate(16))
        obs = env.reset()
        np.testing.assert_array_equal(obs["desired_goal"], sampler.shown[-1][:, -1].astype(np.float32))
        for _ in range(120):
            obs, _, dones, _ = env.step(np.zeros((2, 2), dtype=np.float32))
            if dones.any():
                # The resetting envs' start observations were scored; each got its last candidate.
                assert len(sampler.shown[-1]) == dones.sum()
                np.testing.assert_array_equal(obs["desired_goal"][dones], sampler.shown[-1][:, -1].astype(np.float32))
        assert len(sampler.shown) == 1 + 120 // 50
        np.testing.assert_array_equal(env.chosen_goals[-2:], sampler.shown[-1][:, -1])
    finally:
        env.close()


def test_same_seed_same_goal_sequence_different_seed_differs():
    def sequence(seed):
        env = make_curriculum(n_envs=2, n_candidates=8, seed=seed)
        env.seed(seed)
        env.reset()
        for _ in range(200):
            env.step(np.zeros((2, 2), dtype=np.float32))
        return np.array(env.chosen_goals)

    np.testing.assert_array_equal(sequence(1), sequence(1))
    assert not np.array_equal(sequence(1), sequence(2))
    # Without a model or env.seed call, the seed given to make_vec_env seeds the curriculum too.
    first = [make_curriculum(n_envs=2, n_candidates=8, seed=7).reset()["desired_goal"] for _ in range(2)]
    np.testing.assert_array_equal(*first)


# The ensemble -----------------------------------------------------------------------------------------


def test_batched_mlp_equals_independent_mlps():
    th.manual_seed(0)
    batched = BatchedMLP(4, 5, (8, 7), 1)
    x = th.randn(4, 10, 5)
    out = batched(x)
    layers = [m for m in batched.net if not isinstance(m, nn.ReLU)]
    for k in range(4):
        mlp = nn.Sequential(nn.Linear(5, 8), nn.ReLU(), nn.Linear(8, 7), nn.ReLU(), nn.Linear(7, 1))
        linears = [m for m in mlp if isinstance(m, nn.Linear)]
        for linear, batched_layer in zip(linears, layers, strict=True):
            linear.weight.data = batched_layer.weight.data[k].T.clone()
            linear.bias.data = batched_layer.bias.data[k, 0].clone()
        th.testing.assert_close(out[k], mlp(x[k]))
    # A shared (B, in) input is broadcast to all members.
    th.testing.assert_close(batched(x[0]), batched(x[0].expand(4, -1, -1)))
    # Gradients flow per member: a loss on member 1 only leaves the others' gradients zero.
    batched(x)[1].sum().backward()
    grad = layers[0].weight.grad
    assert grad[1].abs().sum() > 0 and grad[0].abs().sum() == 0 and grad[2:].abs().sum() == 0


def _ensemble_model(algo=DDPG, env_id="MazeA-v0"):
    env = make_curriculum(env_id=env_id)
    return algo(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())


def test_ensemble_td_targets_clipping_and_target_update():
    model = _ensemble_model()
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=2, hidden_sizes=(8,), tau=0.25)
    lo = -1 / (1 - 0.98)
    assert ensemble.return_range == (lo, 0.0)
    # Hand-made batch: 2 members x 3 transitions.
    obs = {key: th.zeros(6, 2) for key in ("observation", "achieved_goal", "desired_goal")}
    batch_kwargs = dict(
        observations=obs,
        actions=th.zeros(6, 2),
        next_observations=obs,
        # Each member's slice differs, so training every member on the first slice changes the loss.
        rewards=th.tensor([[-1.0], [0.0], [-1.0], [0.0], [-1.0], [-1.0]]),
        dones=th.tensor([[0.0], [0.0], [1.0], [1.0], [0.0], [0.0]]),
    )
    from stable_baselines3.common.type_aliases import DictReplayBufferSamples

    batch = DictReplayBufferSamples(**batch_kwargs)
    # Force the target net to output a constant c via its last bias (weights zero).
    last_target = ensemble.q_target.net[-1]
    for c, expected_clipped in ((-100.0, True), (5.0, True), (-3.0, False)):
        with th.no_grad():
            last_target.weight.zero_()
            last_target.bias.fill_(c)
        online = [p.detach().clone() for p in ensemble.q_net.parameters()]
        target_before = [p.detach().clone() for p in ensemble.q_target.parameters()]
        features, _ = ensemble.policy_inputs(obs)
        q_before = ensemble.q_values(features.reshape(2, 3, -1), batch.actions.reshape(2, 3, -1))
        rewards = batch.rewards.view(2, 3)
        dones = batch.dones.view(2, 3)
        raw = rewards + (1 - dones) * 0.98 * c
        targets = raw.clamp(lo, 0.0)
        assert bool((raw != targets).any()) == expected_clipped
        expected_loss = float(((q_before.detach() - targets) ** 2).mean(dim=1).sum()) / 2
        loss = ensemble.train_step(batch)
        assert loss == pytest.approx(expected_loss, rel=1e-5)
        # Polyak: target <- (1 - tau) target + tau * online (online after its step).
        for p_online, p_target, before in zip(
            ensemble.q_net.parameters(), ensemble.q_target.parameters(), target_before, strict=True
        ):
            th.testing.assert_close(p_target, 0.75 * before + 0.25 * p_online.detach())
        assert any(not th.equal(a, b) for a, b in zip(online, ensemble.q_net.parameters(), strict=True))


def test_disagreement_is_std_of_clipped_member_values():
    model = _ensemble_model()
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(8,))
    with th.no_grad():
        last = ensemble.q_net.net[-1]
        last.weight.zero_()
        last.bias.copy_(th.tensor([[[-10.0]], [[-20.0]], [[30.0]]]))
    obs = {key: np.zeros((4, 2), dtype=np.float32) for key in ("observation", "achieved_goal", "desired_goal")}
    delta = ensemble.disagreement(obs)
    # Member values clipped to [-50, 0]: (-10, -20, 0), population std.
    np.testing.assert_allclose(delta.numpy(), np.std([-10.0, -20.0, 0.0]), rtol=1e-5)


def _bfloat16_instructions(monkeypatch, amx, avx512_bf16=False):
    monkeypatch.setattr(th.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(th.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)


def test_actor_passes_in_bfloat16_where_asked_and_on_cpus_with_bfloat16_instructions(monkeypatch):
    cpu = th.device("cpu")
    assert actor_dtype("float32", cpu) == th.float32 and actor_dtype("bfloat16", cpu) == th.bfloat16
    cases = (
        (False, False, th.float32, "none"),
        (True, False, th.bfloat16, "amx_tile"),
        (False, True, th.bfloat16, "avx512_bf16"),
        (True, True, th.bfloat16, "amx_tile+avx512_bf16"),
    )
    for amx, avx512_bf16, expected, recorded in cases:
        _bfloat16_instructions(monkeypatch, amx, avx512_bf16)
        assert actor_dtype("auto", cpu) == expected
        assert cpu_bfloat16() == recorded  # what the cost and precision benchmarks' rows record
    assert actor_dtype("auto", th.device("cuda")) == th.float32  # measured on CPUs only
    with pytest.raises(ValueError, match=r"actor_precision='fp16': use one of \['auto', 'float32', 'bfloat16'\]"):
        actor_dtype("fp16", cpu)
    with pytest.raises(ValueError, match=r"VDSCallback: actor_precision='fp16': use one of"):
        VDSCallback(actor_precision="fp16")
    model = _ensemble_model(env_id="FetchReach-v4")
    space = model.env.observation_space
    space.seed(0)  # SB3 seeds the action space only: the same inputs on every run
    obs = {key: th.as_tensor(np.stack([space[key].sample() for _ in range(64)])) for key in space.spaces}
    features, actions = {}, {}
    for precision in ("float32", "bfloat16"):
        ensemble = QEnsemble(model.policy, gamma=0.98, actor_precision=precision)
        features[precision], actions[precision] = ensemble.policy_inputs(obs)
    # The members' inputs (the actor's normalised features) stay float32; the actions are bfloat16's, near float32's.
    assert th.equal(features["float32"], features["bfloat16"]) and actions["bfloat16"].dtype == th.float32
    assert 0 < float((actions["bfloat16"] - actions["float32"]).abs().max()) < 0.05


def test_a_resumed_ensemble_keeps_the_precision_it_trained_with(tmp_path, monkeypatch):
    _bfloat16_instructions(monkeypatch, amx=True)
    model = DDPG(env=make_curriculum(), seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**TINY_VDS)
    model.learn(200, callback=callback)
    assert callback.ensemble.actor_dtype == th.bfloat16 and callback.get_state()["actor_dtype"] == "bfloat16"
    model.save(tmp_path / "model")
    callback.save(tmp_path / "model")
    # Resumed on a machine without bfloat16 instructions, "auto" keeps the run's bfloat16; a precision asked for wins.
    _bfloat16_instructions(monkeypatch, amx=False)
    for kwargs, expected in (({}, th.bfloat16), ({"actor_precision": "float32"}, th.float32)):
        loaded = DDPG.load(tmp_path / "model", env=make_curriculum())
        assert VDSCallback.load(tmp_path / "model", model=loaded, **kwargs).ensemble.actor_dtype == expected
    # A state of sb3_vds < 0.5.6 trained in float32, the only precision then.
    restored = VDSCallback.load(tmp_path / "model", model=DDPG.load(tmp_path / "model", env=make_curriculum()))
    state = callback.get_state()
    del state["actor_dtype"]
    _bfloat16_instructions(monkeypatch, amx=True)
    restored._restore(state)
    assert restored.ensemble.actor_dtype == th.float32


@pytest.mark.parametrize("disagreement", [*DISAGREEMENT_FUNCTIONS, "callable"])
def test_vds_score_is_f_of_each_candidates_disagreement(disagreement):
    model = _ensemble_model()
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(8,))
    with th.no_grad():
        # Values around -5 (inside the clip range), different per member and per goal.
        ensemble.q_net.net[-1].bias.copy_(th.tensor([[[-4.0]], [[-5.0]], [[-6.0]]]))
    reference = (lambda delta: delta**3) if disagreement == "callable" else DISAGREEMENT_FUNCTIONS[disagreement]
    f = reference if disagreement == "callable" else disagreement
    rng = np.random.default_rng(0)
    obs = {
        key: rng.uniform(-0.9, 0.9, size=(2, 2)).astype(np.float32) for key in ("observation", "achieved_goal", "desired_goal")
    }
    candidates = rng.uniform(-0.9, 0.9, size=(2, 7, 2))
    sampler = VDSCurriculum(ensemble, disagreement=f)
    weights = sampler.weights(choice_of(obs), candidates, {})
    # Reference: each (env, candidate) scored on its own, the candidate in place of the desired goal.
    expected = np.zeros((2, 7))
    for i in range(2):
        for j in range(7):
            row = {key: value[i : i + 1].copy() for key, value in obs.items()}
            row["desired_goal"] = candidates[i, j : j + 1].astype(np.float32)
            expected[i, j] = float(reference(ensemble.disagreement(row))[0])
    np.testing.assert_allclose(weights, expected, rtol=1e-5)
    if disagreement != "uniform":
        assert np.ptp(weights, axis=1).min() > 0  # the candidates are told apart
        selection = sampler.select(choice_of(obs), candidates, rng)
        assert selection.stats["p_entropy"] < 1 and selection.stats["disagreement_max"] > 0
    # Scoring in chunks of 3 rows (across envs) gives the same weights.
    chunked = VDSCurriculum(ensemble, disagreement=f, score_batch_size=3).weights(choice_of(obs), candidates, {})
    np.testing.assert_allclose(chunked, weights, rtol=1e-5)


def test_heatmaps_are_the_samplers_disagreement_over_the_maze():
    from sb3_vds.tools.heatmaps import goal_grid_maps

    model = _ensemble_model(env_id="MazeB-v0")
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(8,))
    with th.no_grad():
        ensemble.q_net.net[-1].bias.copy_(th.tensor([[[-4.0]], [[-5.0]], [[-6.0]]]))
    maze = gym.make("MazeB-v0").unwrapped
    maps = goal_grid_maps(ensemble, maze, "var", resolution=13)
    coords = np.linspace(-1 + 1 / 13, 1 - 1 / 13, 13)
    goals = np.stack(np.meshgrid(coords, coords, indexing="ij"), axis=-1).reshape(-1, 2).astype(np.float32)
    free = maze.is_free(goals).reshape(13, 13)
    # Rows along p0, columns along p1 (MazeB is not symmetric, so a transposed map fails this).
    assert free.any() and (~free).any() and not np.array_equal(free, free.T)
    np.testing.assert_array_equal(maps["free"], free)
    for key in ("p", "q_mean", "delta"):
        np.testing.assert_array_equal(np.isnan(maps[key]), ~free)
    start = np.repeat(maze.start_position.astype(np.float32)[None], free.sum(), axis=0)
    obs = {"observation": start, "achieved_goal": start, "desired_goal": goals[free.ravel()]}
    np.testing.assert_allclose(maps["delta"][free], ensemble.disagreement(obs).numpy(), rtol=1e-5)
    # p is f(delta) = delta^2 normalised over the free cells, as the sampler weighs candidates.
    np.testing.assert_allclose(maps["p"][free], maps["delta"][free] ** 2 / np.sum(maps["delta"][free] ** 2), rtol=1e-5)


def test_ensemble_batches_are_real_shuffled_and_split():
    model = _ensemble_model()
    model.learn(400)
    rng = np.random.default_rng(0)
    real = sample_ensemble_batch(model.replay_buffer, 3, 50, rng, relabel=False)
    assert real.actions.shape == (150, 2)
    # Real transitions keep the goal the env gave them: reward matches it.
    env = model.get_env()
    recomputed = env.env_method(
        "compute_reward",
        real.next_observations["achieved_goal"].numpy(),
        real.observations["desired_goal"].numpy(),
        None,
        indices=[0],
    )[0]
    np.testing.assert_array_equal(real.rewards.numpy().ravel(), recomputed)
    buffer = model.replay_buffer
    stored = {tuple(goal) for goal in buffer.observations["desired_goal"][: buffer.pos].reshape(-1, 2)}

    def is_stored(batch):
        return np.array([tuple(goal) in stored for goal in batch.observations["desired_goal"].numpy()])

    # Real transitions only: every goal is one the env gave an episode (relabelled goals are achieved positions).
    assert is_stored(real).all()
    relabelled = sample_ensemble_batch(model.replay_buffer, 3, 50, rng, relabel=True)
    assert relabelled.actions.shape == (150, 2)
    # HER's 4 relabelled per real transition, shuffled before the split: every member gets both kinds.
    for member in is_stored(relabelled).reshape(3, 50):
        assert 0 < member.sum() < 25
    with pytest.raises(TypeError, match="dict-observation replay buffer"):
        sample_ensemble_batch(object(), 3, 50, rng)  # type: ignore[arg-type]


def test_grown_buffer_trains_on_as_a_larger_one_would():
    def model_with(buffer_size):
        env = make_curriculum()
        return DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **{**tiny(), "buffer_size": buffer_size})

    # One after the other: SB3 seeds the global generators when a model is built.
    large = model_with(1000)
    large.learn(300)
    large.learn(200, reset_num_timesteps=False)
    # A budget-sized buffer is exactly full at the end of its budget (benchmarks size buffers so).
    small = model_with(300)
    small.learn(300)
    assert small.replay_buffer.full and small.replay_buffer.pos == 0
    grow_replay_buffer(small.replay_buffer, 1000, n_added=small.num_timesteps)
    assert small.replay_buffer.buffer_size == 500 and small.replay_buffer.pos == 150 and not small.replay_buffer.full
    small.learn(200, reset_num_timesteps=False)
    # Training went on with the same samples (HER's future goals included), so the same transitions and the
    # same bookkeeping: the grown buffer is the larger one, slot for slot.
    grown, expected = small.replay_buffer, large.replay_buffer
    assert grown.pos == expected.pos == 250 and not grown.full
    for name in ("actions", "rewards", "dones", "timeouts", "ep_start", "ep_length", "_current_ep_start"):
        np.testing.assert_array_equal(getattr(grown, name), getattr(expected, name), err_msg=name)
    for key in grown.observations:
        np.testing.assert_array_equal(grown.observations[key], expected.observations[key])
        np.testing.assert_array_equal(grown.next_observations[key], expected.next_observations[key])
    assert grown.infos.shape == (500, 2) and grown.infos[499, 1] == {}
    with pytest.raises(ValueError, match="shrink"):
        grow_replay_buffer(grown, 400)
    wrapped = model_with(200)
    wrapped.learn(300)
    with pytest.raises(ValueError, match="overwritten transitions"):
        grow_replay_buffer(wrapped.replay_buffer, 1000, n_added=wrapped.num_timesteps)


# Training with every algorithm ------------------------------------------------------------------------


def _algorithms():
    from sb3_contrib import TQC

    return [DDPG, TD3, SAC, TQC]


@pytest.mark.parametrize("her", [True, False], ids=["her", "no-her"])
@pytest.mark.parametrize("algo_index", range(4), ids=["ddpg", "td3", "sac", "tqc"])
def test_every_algorithm_trains_with_vds(algo_index, her):
    algo = _algorithms()[algo_index]
    env = make_curriculum()
    kwargs = tiny()
    if her:
        kwargs["replay_buffer_class"] = HerReplayBuffer
    model = algo(env=env, seed=0, **kwargs)
    callback = VDSCallback(**TINY_VDS)
    model.learn(300, callback=callback)
    assert isinstance(env.curriculum, VDSCurriculum) and env.curriculum is callback.curriculum
    # One ensemble update per policy gradient step (updates_per_step=1): 2 training phases of 4 steps.
    assert callback.n_ensemble_updates == model._n_updates == 8
    assert model.logger.name_to_value["vds/ensemble_loss"] > 0
    # First reset, then 3 auto-resets per env in 150 vec steps; the episodes begun at the last step wait for
    # their goals until the next rollout starts (chosen after its training): none chosen, none pending.
    assert len(env.chosen_goals) == 2 + 2 * 2 and len(env.pending_goals()) == 0


def test_paper_preset_builds_the_papers_ensemble_and_trains_it_every_policy_step():
    from sb3_vds import train
    from sb3_vds.her.presets import PAPER_ENSEMBLE_KWARGS as PAPER_VDS_KWARGS

    # Appendix D: K=3 critic-sized 3 x 256 members, 1000 per member, Adam 1e-3.
    args = train.build_parser().parse_args(["--env", "MazeA-v0", "--ensemble-preset", "paper"])
    train.complete_args(args, None)
    assert train.method_from_args(args).ensemble_kwargs() == PAPER_VDS_KWARGS
    env = make_curriculum()
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**{**PAPER_VDS_KWARGS, "n_candidates": 16})
    model.learn(300, callback=callback)
    ensemble = callback.ensemble
    shapes = [layer.weight.shape for layer in ensemble.q_net.net if not isinstance(layer, nn.ReLU)]
    assert [shape[0] for shape in shapes] == [3] * 4 and [shape[2] for shape in shapes] == [256, 256, 256, 1]
    assert ensemble.tau == 0.05 and ensemble.optimizer.param_groups[0]["lr"] == 1e-3
    assert callback.batch_size == 1000 and env.n_candidates == 16
    # One ensemble update per policy gradient step (updates_per_step=1.0).
    assert callback.n_ensemble_updates == model._n_updates > 0


def test_logging_under_vds_prefix():
    env = make_curriculum()
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    model.learn(400, callback=VDSCallback(**TINY_VDS))
    logged = model.logger.name_to_value
    for key in ("vds/ensemble_loss", "vds/disagreement_mean", "vds/disagreement_max", "vds/p_entropy", "vds/goal_distance"):
        assert key in logged, key
    assert 0 < logged["vds/p_entropy"] <= 1
    assert logged["vds/disagreement_max"] >= logged["vds/disagreement_mean"] >= 0


def test_relabelled_batches_unclipped_targets_and_curriculum_timings(monkeypatch):
    import sb3_vds.curricula.vds.callback

    relabel_flags = []

    def recording(*args, relabel, **kwargs):
        relabel_flags.append((relabel, args[1]))
        return draw_ensemble_batches(*args, relabel=relabel, **kwargs)

    monkeypatch.setattr(sb3_vds.curricula.vds.callback, "draw_ensemble_batches", recording)
    env = make_curriculum()
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**TINY_VDS, relabel=True, clip_return=False)
    model.learn(300, callback=callback)
    assert relabel_flags and all(relabel for relabel, _ in relabel_flags)
    assert sum(n for _, n in relabel_flags) == callback.n_ensemble_updates
    assert callback.ensemble.return_range == (-np.inf, np.inf)
    # Every part of choosing a goal is timed (the cost section's breakdown).
    assert all(seconds > 0 for seconds in env.timings.values()), env.timings


def test_same_seed_same_training():
    def train(seed):
        env = make_curriculum(seed=seed)
        model = DDPG(env=env, seed=seed, replay_buffer_class=HerReplayBuffer, **tiny())
        model.learn(300, callback=VDSCallback(**TINY_VDS))
        return np.array(env.chosen_goals), th.cat([p.flatten() for p in model.policy.parameters()])

    goals_a, params_a = train(5)
    goals_b, params_b = train(5)
    np.testing.assert_array_equal(goals_a, goals_b)
    th.testing.assert_close(params_a, params_b, rtol=0, atol=0)


# Save, load, resume -----------------------------------------------------------------------------------


def test_save_load_continue_gives_identical_ensemble_and_goals(tmp_path):
    env = make_curriculum()
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**{**TINY_VDS, "updates_per_step": 0.3})  # 4 gradient steps a call leave a fraction
    model.learn(300, callback=callback)
    path = tmp_path / "model"
    model.save(path)
    callback.save(path)

    env2 = make_curriculum()
    loaded = DDPG.load(path, env=env2)
    restored = VDSCallback.load(path, model=loaded)
    assert restored.n_ensemble_updates == callback.n_ensemble_updates
    # The ensemble's batch stream and the fraction of an update owed continue where they were.
    assert restored._rng.bit_generator.state == callback._rng.bit_generator.state
    assert callback._update_budget > 0 and restored._update_budget == pytest.approx(callback._update_budget)
    obs = {
        key: np.random.default_rng(0).uniform(-0.5, 0.5, size=(20, 2)).astype(np.float32)
        for key in env.observation_space.spaces
    }
    th.testing.assert_close(restored.ensemble.disagreement(obs), callback.ensemble.disagreement(obs))
    for a, b in zip(restored.ensemble.q_target.parameters(), callback.ensemble.q_target.parameters(), strict=True):
        th.testing.assert_close(a, b)
    assert str(restored.ensemble.optimizer.state_dict()) == str(callback.ensemble.optimizer.state_dict())
    # The same start state and candidates give the same goals with the restored generators.
    candidates = np.random.default_rng(1).uniform(-0.5, 0.5, size=(2, 32, 2))
    start = {key: value[:2] for key, value in obs.items()}
    picks = [e.curriculum.select(choice_of(start), candidates, e._rng).chosen for e in (env, env2)]
    np.testing.assert_array_equal(*picks)
    assert env2.get_curriculum_state() == env.get_curriculum_state()
    # And training goes on.
    loaded.learn(200, callback=restored, reset_num_timesteps=False)
    assert restored.n_ensemble_updates > callback.n_ensemble_updates


# Bad input --------------------------------------------------------------------------------------------


def test_one_member_trains_with_uniform_disagreement(monkeypatch):
    # Bad inputs are tests/test_bad_inputs.py's; a single member is refused for every disagreement but "uniform",
    # which weighs every candidate alike, so one member must train and choose with equal probabilities.
    seen = []
    real = WeightedCurriculum.probabilities

    def spy(self, choice, candidates, stats):
        probs = real(self, choice, candidates, stats)
        seen.append((self, probs, dict(stats)))
        return probs

    monkeypatch.setattr(WeightedCurriculum, "probabilities", spy)
    env = make_curriculum(n_candidates=8)
    callback = VDSCallback(ensemble_size=1, disagreement="uniform", n_candidates=8, hidden_sizes=(8,), batch_size=16)
    DDPG(env=env, replay_buffer_class=HerReplayBuffer, **tiny()).learn(400, callback=callback)
    assert callback.ensemble.ensemble_size == 1 and callback.n_ensemble_updates > 0
    scored = [(probs, stats) for curriculum, probs, stats in seen if isinstance(curriculum, VDSCurriculum)]
    assert len(scored) >= 2  # the ensemble scored the candidates at episode starts after it first trained
    for probs, stats in scored:
        np.testing.assert_allclose(probs, 1.0 / 8)
        assert stats["disagreement_max"] == 0.0  # one member: no spread


class _NoGoalSampling(gym.Env):
    """A goal-shaped env without any goal distribution sb3_vds could use."""

    def __init__(self):
        box = gym.spaces.Box(-1, 1, (2,))
        self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = box

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_unknown_goal_env_needs_a_proposer():
    with pytest.raises(ValueError, match="proposer"):
        VecGoalCurriculum(DummyVecEnv([_NoGoalSampling]))
    subproc = SubprocVecEnv([_NoGoalSampling])
    try:
        with pytest.raises(ValueError, match="CurriculumGoalWrapper"):
            VecGoalCurriculum(subproc)
        with pytest.raises(ValueError, match="wrapper_kwargs"):
            VecGoalCurriculum(subproc, proposer=lambda env, n, rng: np.zeros((n, 2)))
    finally:
        subproc.close()


class _GoalAttrEnv(_NoGoalSampling):
    """A custom goal env that keeps its goal in ``self.goal`` (set at reset), like gymnasium-robotics."""

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.goal = obs["desired_goal"].copy()
        return obs, info


def _corner_sampler(env, n, rng):
    return np.column_stack([rng.uniform(0.5, 1.0, size=n), rng.uniform(0.5, 1.0, size=n)]).astype(np.float32)


@pytest.mark.parametrize("vec_env_cls", [DummyVecEnv, SubprocVecEnv])
def test_proposer_through_the_gym_wrapper(vec_env_cls):
    from sb3_vds import CurriculumGoalWrapper

    venv = make_vec_env(
        _GoalAttrEnv,
        n_envs=2,
        seed=0,
        vec_env_cls=vec_env_cls,
        wrapper_class=CurriculumGoalWrapper,
        wrapper_kwargs=dict(proposer=_corner_sampler),
    )
    env = VecGoalCurriculum(venv, n_candidates=8)
    try:
        obs = env.reset()
        assert np.all(obs["desired_goal"] >= 0.5)
        np.testing.assert_array_equal(np.array(env.get_attr("goal"), dtype=np.float32), obs["desired_goal"])
    finally:
        env.close()


def test_callback_keeps_the_curriculums_candidates_unless_given():
    env = make_curriculum(n_candidates=8)
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    model.learn(10, callback=VDSCallback(**{**TINY_VDS, "n_candidates": None}))
    assert env.n_candidates == env.curriculum.n_candidates == 8
    model.learn(10, callback=VDSCallback(**TINY_VDS))
    assert env.n_candidates == TINY_VDS["n_candidates"] and env.default_n_candidates == 8
    # A callback given none takes the wrapper's own N, not the one an earlier callback chose.
    model.learn(10, callback=VDSCallback(**{**TINY_VDS, "n_candidates": None}))
    assert env.n_candidates == env.curriculum.n_candidates == 8


def test_a_save_that_fails_midway_leaves_the_saved_model_as_it_was(tmp_path, monkeypatch):
    import errno
    import zipfile

    model = DDPG(env=make_curriculum(), seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**TINY_VDS)
    model.learn(200, callback=callback)
    model.save(tmp_path / "model")
    before = (tmp_path / "model.zip").read_bytes()
    real_writestr = zipfile.ZipFile.writestr

    def full_disk(archive, name, data, *args, **kwargs):
        if name == callback.STATE_ENTRY:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_writestr(archive, name, data, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", full_disk)
    with pytest.raises(OSError, match=r"model\.zip\.tmp"):
        callback.save(tmp_path / "model")
    # The model's zip is the one model.save wrote, byte for byte, and no temporary file is left.
    assert (tmp_path / "model.zip").read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]
    monkeypatch.undo()
    callback.save(tmp_path / "model")
    assert VDSCallback.load(tmp_path / "model").n_candidates == TINY_VDS["n_candidates"]


def test_load_overrides_win_over_the_saved_settings(tmp_path):
    env = make_curriculum()
    model = DDPG(env=env, seed=0, replay_buffer_class=HerReplayBuffer, **tiny())
    callback = VDSCallback(**TINY_VDS)
    model.learn(200, callback=callback)
    model.save(tmp_path / "model")
    callback.save(tmp_path / "model")
    env2 = make_curriculum()
    loaded = DDPG.load(tmp_path / "model", env=env2)
    restored = VDSCallback.load(tmp_path / "model", model=loaded, n_candidates=16)
    assert restored.n_candidates == env2.n_candidates == 16
    with pytest.raises(ValueError, match="no VDS state"):
        DDPG("MultiInputPolicy", make_curriculum()).save(tmp_path / "plain")
        VDSCallback.load(tmp_path / "plain")
