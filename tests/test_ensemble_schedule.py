"""The value ensemble as its authors trained it: targets moved once per cycle, Xavier members, its own normaliser,
tanh of the variance, and the presets that name their configurations."""

import copy
import multiprocessing
import os
from unittest import mock

import numpy as np
import pytest
import torch as th
from conftest import tiny_ddpg_her
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.curricula.selectors import DISAGREEMENT_FUNCTIONS
from sb3_vds.curricula.vds.ensemble import BatchedLinear, QEnsemble
from sb3_vds.her.presets import ENSEMBLE_PRESETS
from sb3_vds.tools.naming import format_method, parse_method

KEYS = ("observation", "achieved_goal", "desired_goal")


def _model(seed=0):
    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=seed))
    return DDPG(env=env, seed=seed, **tiny_ddpg_her())


def _batches(n_steps, rows, seed=0):
    rng = np.random.default_rng(seed)

    def obs():
        return {key: th.as_tensor(rng.uniform(-1, 1, size=(n_steps * rows, 2)), dtype=th.float32) for key in KEYS}

    return DictReplayBufferSamples(
        observations=obs(),
        actions=th.as_tensor(rng.uniform(-1, 1, size=(n_steps * rows, 2)), dtype=th.float32),
        next_observations=obs(),
        dones=th.zeros(n_steps * rows, 1),
        rewards=-th.as_tensor(rng.uniform(size=(n_steps * rows, 1)) < 0.7, dtype=th.float32),
        discounts=None,
    )


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def test_targets_move_once_per_cycle_after_its_updates():
    model = _model()
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(16, 16), tau=0.05)
    assert ensemble.target_update == "cycle"
    batches = _batches(5, 3 * 8)
    # The reference: the same ensemble whose targets never move within the cycle (tau 0, after every update),
    # then one Polyak 0.95 step by hand.
    frozen = copy.deepcopy(ensemble)
    frozen.policy = ensemble.policy
    frozen.tau, frozen.target_update = 0.0, "update"
    target_before = _params(ensemble.q_target)
    losses, _ = ensemble.train_steps(batches, 5)
    reference_losses, _ = frozen.train_steps(batches, 5)
    assert losses == reference_losses
    for a, b in zip(ensemble.q_net.parameters(), frozen.q_net.parameters(), strict=True):
        assert th.equal(a, b)
    for target, before, online in zip(ensemble.q_target.parameters(), target_before, ensemble.q_net.parameters(), strict=True):
        th.testing.assert_close(target, 0.95 * before + 0.05 * online, rtol=0, atol=1e-7)
    # The targets moved by exactly one step of 0.05, not five.
    moved = sum(float((t - b).abs().sum()) for t, b in zip(ensemble.q_target.parameters(), target_before, strict=True))
    assert moved > 0


def test_targets_after_every_update_only_when_asked():
    model = _model()
    ensemble = QEnsemble(model.policy, gamma=0.98, ensemble_size=2, hidden_sizes=(8,), tau=0.05, target_update="update")
    stepwise = copy.deepcopy(ensemble)
    stepwise.policy = ensemble.policy
    batches = _batches(4, 2 * 6)
    ensemble.train_steps(batches, 4)
    rows = 2 * 6
    for step in range(4):
        one = DictReplayBufferSamples(
            observations={k: v[step * rows : (step + 1) * rows] for k, v in batches.observations.items()},
            actions=batches.actions[step * rows : (step + 1) * rows],
            next_observations={k: v[step * rows : (step + 1) * rows] for k, v in batches.next_observations.items()},
            dones=batches.dones[step * rows : (step + 1) * rows],
            rewards=batches.rewards[step * rows : (step + 1) * rows],
            discounts=None,
        )
        stepwise.train_step(one)  # a cycle of one update: its target step right after it
    for a, b in zip(ensemble.q_target.parameters(), stepwise.q_target.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=1e-7)
    with pytest.raises(ValueError, match=r"target_update='often': use one of \['cycle', 'update'\]"):
        QEnsemble(model.policy, gamma=0.98, target_update="often")
    with pytest.raises(ValueError, match=r"VDSCallback: target_update='often': use one of"):
        VDSCallback(target_update="often")


def _checked_train_steps(counter):
    """QEnsemble.train_steps that checks, in whichever process trains (the worker's shares the tensors), that the
    targets after a cycle are 0.95 of those before it plus 0.05 of the online members after it."""
    train_steps = QEnsemble.train_steps

    def spy(self, batches, n_steps, policy=None):
        before = _params(self.q_target)
        result = train_steps(self, batches, n_steps, policy)
        for target, old, online in zip(self.q_target.parameters(), before, self.q_net.parameters(), strict=True):
            expected = 0.95 * old + 0.05 * online.detach()
            if not th.allclose(target, expected, rtol=0, atol=1e-6):
                raise AssertionError(f"targets off the once-per-cycle rule by {float((target - expected).abs().max())}")
        with counter.get_lock():
            counter.value += 1
        return result

    return spy


@pytest.mark.parametrize("background", [False, True])
def test_every_cycle_of_a_run_and_its_resume_follows_the_rule(tmp_path, background):
    if background and not os.uname().sysname == "Linux":
        pytest.skip("background updates fork a worker (Linux)")
    cycles = multiprocessing.get_context("fork").Value("i", 0)
    settings = dict(ensemble_size=2, hidden_sizes=(8,), batch_size=8, n_candidates=16, updates_per_step=1.5)
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        with mock.patch.object(QEnsemble, "train_steps", _checked_train_steps(cycles)):
            model = _model()
            callback = VDSCallback(background_updates=background, **settings)
            model.learn(400, callback=callback)
            # A rollout every 50 vec steps (100 env steps), trained after step 100: 3 cycles of 4 policy and 6
            # ensemble updates.
            assert cycles.value == 3 and callback.n_ensemble_updates == 18
            path = tmp_path / "model"
            model.save(path)
            callback.save(path)
            loaded = DDPG.load(path, env=VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0)))
            restored = VDSCallback.load(path, model=loaded, background_updates=background)
            assert restored.target_update == "cycle" and restored.ensemble.target_update == "cycle"
            loaded.learn(200, callback=restored, reset_num_timesteps=False)
    finally:
        th.set_num_threads(threads)
    assert cycles.value == 3 + 2 and restored.n_ensemble_updates == 18 + 12


def test_xavier_members_and_the_torch_option():
    th.manual_seed(0)
    layer = BatchedLinear(3, 200, 100).requires_grad_(False)
    bound = np.sqrt(6.0 / 300)
    assert float(layer.weight.abs().max()) <= bound and float(layer.weight.abs().max()) > 0.95 * bound
    assert th.equal(layer.bias, th.zeros_like(layer.bias))
    # Glorot uniform: variance 2 / (in + out).
    assert float(layer.weight.var()) == pytest.approx(2.0 / 300, rel=0.05)
    torch_layer = BatchedLinear(3, 200, 100, init="torch").requires_grad_(False)
    assert float(torch_layer.weight.abs().max()) <= 1 / np.sqrt(200) and float(torch_layer.bias.abs().max()) > 0
    with pytest.raises(ValueError, match=r"init='he': use one of \['xavier', 'torch'\]"):
        BatchedLinear(3, 4, 4, init="he")


def test_own_normalizer_is_fed_the_real_transitions_once():
    model = _model()
    callback = VDSCallback(ensemble_size=2, hidden_sizes=(8,), batch_size=8, n_candidates=16)
    model.learn(300, callback=callback)
    normalizer = callback.ensemble.obs_normalizer
    assert normalizer is not None
    buffer = model.replay_buffer
    stored = buffer.pos * buffer.n_envs
    for key in KEYS:
        stats = normalizer.stats[key]
        # Every stored observation once: the 300 steps' 150 rows of 2 envs, rollout by rollout.
        assert int(stats.count) == stored == 300
        values = buffer.observations[key][: buffer.pos].reshape(stored, -1).astype(np.float64)
        np.testing.assert_allclose(stats.mean.numpy(), values.mean(axis=0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(stats.std.numpy(), np.maximum(values.std(axis=0), 1e-2), rtol=1e-4)
    # The members read the ensemble's normalised inputs, clipped to +-5, not the actor's features.
    obs = {key: th.as_tensor(buffer.observations[key][:4, 0]) for key in KEYS}
    features = callback.ensemble.features(obs)
    expected = th.cat([normalizer.normalize(key, obs[key]) for key in model.observation_space.spaces], dim=1)
    assert th.equal(features, expected)
    policy_side = VDSCallback(ensemble_size=2, hidden_sizes=(8,), batch_size=8, n_candidates=16, normalizer="policy")
    _model().learn(200, callback=policy_side)
    assert policy_side.ensemble.obs_normalizer is None


def test_tanh_is_tanh_of_the_variance():
    delta = th.tensor([0.0, 0.5, 1.0, 3.0])
    th.testing.assert_close(DISAGREEMENT_FUNCTIONS["tanh"](delta), th.tanh(delta**2))
    th.testing.assert_close(DISAGREEMENT_FUNCTIONS["var"](delta), delta**2)


def test_presets_are_the_authors_configurations():
    maze, fetch = ENSEMBLE_PRESETS["authors-maze"], ENSEMBLE_PRESETS["authors-fetch"]
    common = dict(ensemble_size=3, hidden_sizes=(256, 256, 256), learning_rate=1e-3, tau=0.05, target_update="cycle")
    common.update(init="xavier", normalizer="own", n_candidates=1000)
    assert maze == {**common, "batch_size": 256, "updates_per_step": 1.0}
    # 100 ensemble updates per cycle of 40 policy updates.
    assert fetch == {**common, "batch_size": 1000, "updates_per_step": 2.5}
    for name in ("authors-maze", "authors-fetch"):
        method = parse_method(f"ddpg+her+vds[{name}-ensemble]")
        assert method.ensemble_preset == name and format_method(method) == f"ddpg+her+vds[{name}-ensemble]"
        assert VDSCallback(**method.ensemble_kwargs()).target_update == "cycle"
    schedule = parse_method("ddpg+her+vds[target-update=update,init=torch,normalizer=policy]")
    assert dict(schedule.ensemble) == {"target_update": "update", "init": "torch", "normalizer": "policy"}
    assert schedule.cli_args()[-6:] == [
        "--ensemble-target-update", "update", "--ensemble-init", "torch", "--ensemble-normalizer", "policy",
    ]  # fmt: skip


def test_members_train_in_bfloat16_only_where_asked(tmp_path):
    model = _model()
    exact = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(64, 64))
    fast = QEnsemble(model.policy, gamma=0.98, ensemble_size=3, hidden_sizes=(64, 64), member_precision="bfloat16")
    fast.load_state_dict(exact.state_dict())
    assert exact.member_dtype == th.float32 and fast.member_dtype == th.bfloat16
    obs = {key: np.random.default_rng(1).uniform(-1, 1, size=(32, 2)).astype(np.float32) for key in KEYS}
    # Candidates are scored in float32 either way: the same numbers, bit for bit.
    assert th.equal(exact.clipped_values(obs), fast.clipped_values(obs))
    inputs = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, size=(3, 32, 8)), dtype=th.float32)
    low = fast.q_net(inputs, th.bfloat16)
    assert low.dtype == th.float32
    th.testing.assert_close(low, exact.q_net(inputs), rtol=0, atol=0.05)
    batches = _batches(3, 3 * 32)
    losses, _ = exact.train_steps(batches, 3)
    fast_losses, _ = fast.train_steps(batches, 3)
    # Trained in bfloat16 (not the same numbers), near float32's; weights, targets and Adam's moments stay float32.
    assert fast_losses != losses
    np.testing.assert_allclose(fast_losses, losses, rtol=0.05)
    assert all(p.dtype == th.float32 for p in (*fast.q_net.parameters(), *fast.q_target.parameters()))
    assert all(v.dtype == th.float32 for s in fast.optimizer.state.values() for k, v in s.items() if k != "step")
    for a, b in zip(fast.q_net.parameters(), exact.q_net.parameters(), strict=True):
        th.testing.assert_close(a, b, rtol=0, atol=0.01)
    with pytest.raises(ValueError, match=r"member_precision='fp16': use one of \['float32', 'bfloat16'\]"):
        QEnsemble(model.policy, gamma=0.98, member_precision="fp16")
    with pytest.raises(ValueError, match=r"VDSCallback: member_precision='fp16': use one of"):
        VDSCallback(member_precision="fp16")
    method = parse_method("ddpg+her+vds[member-precision=bfloat16]")
    assert method.cli_args()[-2:] == ["--ensemble-member-precision", "bfloat16"]
    assert VDSCallback(**method.ensemble_kwargs()).member_precision == "bfloat16"
    # A run trained so resumes so (test_compatibility: a state saved before the option existed, in float32).
    callback = VDSCallback(ensemble_size=2, n_candidates=16, hidden_sizes=(8,), batch_size=8, member_precision="bfloat16")
    model.learn(150, callback=callback)
    model.save(tmp_path / "model")
    callback.save(tmp_path / "model")
    loaded = VDSCallback.load(tmp_path / "model", model=DDPG.load(tmp_path / "model", env=_model().env))
    assert loaded.member_precision == "bfloat16" and loaded.ensemble.member_dtype == th.bfloat16
