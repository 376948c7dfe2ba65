"""The ensemble's updates in a worker process beside the policy's training give the sequential run's numbers.

MazeA, 2 envs, the default configuration (the actor normalises its inputs and updates the statistics while
the policy trains, so an update that read the live actor instead of the frozen copy would differ).
"""

import json
import math
import multiprocessing
import os
import signal
import sys
from unittest import mock

import numpy as np
import pytest
import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.utils import set_random_seed

from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.common.signals import HANDLED_SIGNALS
from sb3_vds.curricula.vds.ensemble import QEnsemble
from sb3_vds.her.presets import her_kwargs


@pytest.fixture(autouse=True)
def one_torch_thread():
    # As the CLI and the grids train: the worker process trains on one thread, the numbers compared are those.
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def _train(background, steps=500, **vds_kwargs):
    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0))
    kwargs = her_kwargs("ddpg", env=env)
    kwargs["policy_kwargs"]["net_arch"] = [16]
    model = DDPG(env=env, seed=0, **kwargs)
    settings = dict(ensemble_size=2, hidden_sizes=(8,), batch_size=16, n_candidates=16)
    vds = VDSCallback(background_updates=background, **{**settings, **vds_kwargs})
    model.learn(steps, callback=vds)
    return model, vds


def test_background_updates_give_the_sequential_numbers():
    main = os.getpid()
    in_main = []
    train_steps = QEnsemble.train_steps

    def spy(self, batches, n_steps, policy=None):
        # Inherited by the forked worker: there it trains; in this process it only counts.
        if os.getpid() == main:
            in_main.append(n_steps)
        return train_steps(self, batches, n_steps, policy)

    with mock.patch.object(QEnsemble, "train_steps", spy):
        sequential_model, sequential = _train(False)
        on_main = list(in_main)
        background_model, background = _train(True)
    # The sequential run trained here, the background run's updates all in its worker process.
    assert sum(on_main) == 80 and in_main == on_main
    assert sequential.n_ensemble_updates == background.n_ensemble_updates == 80
    for ensemble_state in (lambda cb: cb.ensemble.state_dict(), lambda cb: cb.ensemble.optimizer.state_dict()["state"]):
        a, b = ensemble_state(sequential), ensemble_state(background)
        assert a.keys() == b.keys()
        for key in a:
            values_a = a[key] if isinstance(a[key], dict) else {"": a[key]}
            values_b = b[key] if isinstance(b[key], dict) else {"": b[key]}
            for name in values_a:
                assert th.equal(values_a[name], values_b[name]), (key, name)
    np.testing.assert_array_equal(sequential.goal_env.chosen_goals, background.goal_env.chosen_goals)
    for a, b in zip(sequential_model.policy.state_dict().values(), background_model.policy.state_dict().values(), strict=True):
        assert th.equal(a, b)
    assert background.update_seconds > 0 and not background.ensemble._pending
    # learn() ends the worker process; a second learn() starts another and still matches.
    assert not background.ensemble._worker and not multiprocessing.active_children()
    for model, vds in ((sequential_model, sequential), (background_model, background)):
        set_random_seed(1)  # the process-wide streams (HER's sampling) as the other model found them
        model.learn(200, callback=vds, reset_num_timesteps=False)
    assert background.n_ensemble_updates == sequential.n_ensemble_updates > 80
    for a, b in zip(sequential.ensemble.state_dict().values(), background.ensemble.state_dict().values(), strict=True):
        assert th.equal(a, b)


def test_a_background_update_that_diverges_stops_training():
    with mock.patch.object(QEnsemble, "train_steps", lambda self, batches, n_steps, policy=None: ([math.nan] * n_steps, 0.0)):
        with pytest.raises(RuntimeError, match=r"ensemble diverged \(TD loss nan at update 1\)"):
            _train(True, steps=300)


def test_background_updates_default_to_a_spare_core(monkeypatch):
    monkeypatch.setattr(QEnsemble, "spare_core", lambda self: True)
    _, vds = _train(None, steps=300)
    assert vds.ensemble._frozen  # the worker's copy of the actor: the updates ran in the worker
    monkeypatch.setattr(QEnsemble, "spare_core", lambda self: False)
    _, vds = _train(None, steps=300)
    assert not vds.ensemble._frozen
    # One update a rollout (SAC's every second step) stays in the loop, spare core or not.
    monkeypatch.setattr(QEnsemble, "spare_core", lambda self: True)
    _, vds = _train(None, steps=300, updates_per_step=0.05)
    assert vds.n_ensemble_updates == 4 and not vds.ensemble._frozen
    with pytest.raises(TypeError, match="background_updates must be True or False"):
        VDSCallback(background_updates="yes")


def test_a_worker_that_fails_or_dies_stops_training_with_its_cause(tmp_path):
    main = os.getpid()
    train_steps = QEnsemble.train_steps
    handlers = tmp_path / "handlers.json"

    def failing(self, batches, n_steps, policy=None):
        if os.getpid() != main:
            # A Ctrl-C or a scheduler's SIGTERM/SIGUSR1 reaches the process group: the run stops its worker itself.
            ignored = {signal.Signals(s).name: signal.getsignal(s) == signal.SIG_IGN for s in HANDLED_SIGNALS}
            handlers.write_text(json.dumps(ignored))
            raise ValueError("no memory for the batch")
        return train_steps(self, batches, n_steps, policy)

    with mock.patch.object(QEnsemble, "train_steps", failing):
        with pytest.raises(RuntimeError, match=r"(?s)worker process failed during its updates.*ValueError: no memory"):
            _train(True, steps=300)
    assert not multiprocessing.active_children()  # ended by the failure, not left waiting
    assert json.loads(handlers.read_text()) == {"SIGINT": True, "SIGTERM": True, "SIGUSR1": True}
    assert signal.getsignal(signal.SIGUSR1) == signal.SIG_DFL  # this process's own handlers untouched

    def dying(self, batches, n_steps, policy=None):
        if os.getpid() != main:
            os._exit(7)  # as the kernel's OOM killer would end it: no reply
        return train_steps(self, batches, n_steps, policy)

    with mock.patch.object(QEnsemble, "train_steps", dying):
        with pytest.raises(RuntimeError, match=r"worker process \(pid \d+\) ended with exit code 7.*background_updates=False"):
            _train(True, steps=300)
    assert not multiprocessing.active_children()


def test_where_the_worker_cannot_be_forked_the_updates_stay_in_the_loop(monkeypatch):
    _, vds = _train(False, steps=10)
    assert vds.ensemble.spare_core() == (len(os.sched_getaffinity(0)) > 1)  # Linux, one torch thread
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not vds.ensemble.spare_core()
    with pytest.raises(ValueError, match=r"needs Linux \(this is darwin\): pass None"):
        VDSCallback(background_updates=True)
