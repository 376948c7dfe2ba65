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
    for key in ("target_update", "init", "normalizer", "member_precision"):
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
    assert restored.member_precision == "float32" and restored.ensemble.member_dtype == th.float32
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


def test_arguments_and_names_renamed_in_0_6_still_work_with_a_warning(tmp_path):
    import pytest

    from sb3_vds.common import rewards
    from sb3_vds.curricula.vds.ensemble import QEnsemble
    from sb3_vds.envs import goal_sources
    from sb3_vds.tools.run_dir import SUMMARY_FIELDS, check_summary

    def maze_goals(env, n, rng):
        return env.sample_goals(n, rng)

    with pytest.warns(DeprecationWarning, match=r"VecGoalCurriculum\(candidate_sampler=\.\.\.\) is deprecated .*proposer="):
        env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=1, seed=0), candidate_sampler=maze_goals)
    assert (
        env._sources[0].origin
        == "proposer test_arguments_and_names_renamed_in_0_6_still_work_with_a_warning.<locals>.maze_goals"
    )
    with pytest.raises(TypeError, match=r"pass proposer= alone \(candidate_sampler= is its deprecated name\)"):
        VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=1, seed=0), proposer=maze_goals, candidate_sampler=maze_goals)
    with pytest.warns(DeprecationWarning, match="use builtin_proposer"):
        assert goal_sources.builtin_candidate_sampler is goal_sources.builtin_proposer
    with pytest.warns(DeprecationWarning, match="use return_range"):
        assert rewards.target_clip is rewards.return_range
    with pytest.raises(AttributeError, match="no attribute 'sampler'"):
        rewards.sampler  # noqa: B018

    # A model whose policy_kwargs name the clip as 0.5 did (target_q_clip) builds, saves and loads with it.
    kwargs = her_kwargs("ddpg", max_episode_steps=50)
    kwargs["policy_kwargs"]["target_q_clip"] = kwargs["policy_kwargs"].pop("return_range")
    with pytest.warns(DeprecationWarning, match=r"HerTD3Policy\(target_q_clip=\.\.\.\) is deprecated"):
        model = DDPG(env=env, seed=0, **{**kwargs, "buffer_size": 1_000})
    assert model.policy.return_range == pytest.approx((-50.0, 0.0))
    model.save(tmp_path / "model.zip")
    with pytest.warns(DeprecationWarning, match="target_q_clip"):
        assert DDPG.load(tmp_path / "model.zip", env=env).policy.return_range == pytest.approx((-50.0, 0.0))

    with pytest.warns(DeprecationWarning) as caught:
        ensemble = QEnsemble(model.policy, gamma=0.98, n_members=2, clip_range=(-10.0, 0.0), hidden_sizes=(8,))
    assert [str(w.message) for w in caught] == [
        "QEnsemble(n_members=...) is deprecated (removed in 0.7): pass ensemble_size=...",
        "QEnsemble(clip_range=...) is deprecated (removed in 0.7): pass return_range=...",
    ]
    assert ensemble.ensemble_size == 2 and ensemble.return_range == (-10.0, 0.0)

    # A summary written before 0.6 is read under the new key.
    summary = {key: ("x" if kind is str else 1) for key, kind in SUMMARY_FIELDS.items()}
    read = check_summary({**summary, "infeasible_goal_share": 0.25}, "summary.json")
    assert read["unreachable_goal_share"] == 0.25 and "infeasible_goal_share" not in read
    with pytest.raises(ValueError, match="both 'infeasible_goal_share' and 'unreachable_goal_share'"):
        check_summary({**summary, "infeasible_goal_share": 0.25, "unreachable_goal_share": 0.25}, "summary.json")
    env.close()
