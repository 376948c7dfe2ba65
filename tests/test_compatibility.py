"""What sb3_vds 0.5 saved still loads: a VDS state without 0.6's ensemble settings resumes as it trained, and
objects pickled under the module paths of 0.5 (an SB3 zip names its policy class by path) resolve."""

import io
import pickle
import subprocess
import sys
import zipfile

import torch as th
from conftest import ROOT, tiny_ddpg_her
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.curricula.state import STATE_ENTRY
from sb3_vds.her.policies import HerTD3Policy
from sb3_vds.her.presets import her_kwargs


def _as_saved_by_0_5(path):
    """Rewrite the VDS state in the model's zip as sb3_vds 0.5 wrote it: none of 0.6's settings or counters."""
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    state = th.load(io.BytesIO(entries[STATE_ENTRY]), weights_only=False)
    for key in ("target_update", "init", "normalizer"):
        del state["config"][key]
    del state["normalized_steps"]
    state["config"]["n_candidates"] = None  # 0.5 kept a callback's N in the wrapper's state when it was given none
    buffer = io.BytesIO()
    th.save(state, buffer)
    entries[STATE_ENTRY] = buffer.getvalue()
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)


def test_a_vds_state_of_0_5_resumes_with_the_schedule_it_trained_with(tmp_path):
    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0))
    model = DDPG(env=env, seed=0, **tiny_ddpg_her())
    settings = dict(ensemble_size=2, hidden_sizes=(8,), batch_size=8, n_candidates=16)
    # As 0.5 trained: targets after every update, PyTorch's initialisation, the policy's normaliser.
    callback = VDSCallback(target_update="update", init="torch", normalizer="policy", **settings)
    model.learn(300, callback=callback)
    path = tmp_path / "model.zip"
    model.save(path)
    callback.save(path)
    _as_saved_by_0_5(path)
    loaded = DDPG.load(path, env=VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0)))
    restored = VDSCallback.load(path, model=loaded)
    assert (restored.target_update, restored.init, restored.normalizer) == ("update", "torch", "policy")
    assert restored.ensemble.target_update == "update" and restored.ensemble.obs_normalizer is None
    assert restored.n_candidates == 16 and loaded.get_env().n_candidates == 16
    for a, b in zip(restored.ensemble.parameters(), callback.ensemble.parameters(), strict=True):
        assert th.equal(a, b)
    loaded.learn(200, callback=restored, reset_num_timesteps=False)
    assert restored.n_ensemble_updates > callback.n_ensemble_updates


def test_objects_pickled_under_the_module_paths_of_0_5_load():
    # A policy class as SB3's zip pickles it, by its 0.5 path: the old module is the new one.
    old = pickle.dumps(HerTD3Policy, protocol=0).replace(b"sb3_vds.her.policies", b"sb3_vds.policies")
    assert b"sb3_vds.policies" in old and pickle.loads(old) is HerTD3Policy
    # In a fresh process, importing a module by its 0.5 path warns and gives the new module.
    code = (
        "import warnings, pickle; warnings.simplefilter('error', DeprecationWarning)\n"
        "import sb3_vds\n"
        "from sb3_vds.her.policies import HerTD3Policy\n"
        "try:\n"
        "    import sb3_vds.presets\n"
        "except DeprecationWarning as warning:\n"
        "    print('warned:', warning)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert "warned: sb3_vds: the module sb3_vds.presets moved to sb3_vds.her.presets" in result.stdout, result.stderr
    assert her_kwargs("ddpg", max_episode_steps=50)["policy"] is HerTD3Policy
