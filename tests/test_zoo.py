"""RL Baselines3 Zoo by configuration alone: ``--gym-packages sb3_vds --conf-file sb3_vds.zoo``."""

import csv
import importlib
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_ZOO
from rl_zoo3.utils import get_class_by_name
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env

import sb3_vds.zoo
from sb3_vds import VDSCallback
from sb3_vds.curricula.base import UniformCurriculum
from sb3_vds.curricula.vds.curriculum import VDSCurriculum
from sb3_vds.curricula.wrapper import find_curriculum
from sb3_vds.her.presets import ALGORITHMS, her_original_kwargs

ROOT = pathlib.Path(__file__).resolve().parent.parent
ZOO_ENVS = ["MazeA-v0", "MazeB-v0", "MazeC-v0", "FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4", "FetchSlide-v4"]


def zoo_arguments(algo, env_id, log_folder, n_timesteps=400, packages=("sb3_vds",), conf="sb3_vds.zoo"):
    """The documented command's arguments, with a tiny budget and a small evaluation (on the zoo's wrapped eval env)."""
    return [
        *("--algo", algo, "--env", env_id, "--gym-packages", *packages, "--conf-file", conf),
        *("-n", str(n_timesteps), "--eval-freq", "200", "--eval-episodes", "2", "--num-threads", "1"),
        *("-f", str(log_folder), "--seed", "0", *TINY_ZOO),
    ]


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_hyperparams_per_algo(algo):
    entries = sb3_vds.zoo.zoo_hyperparams(algo)
    assert set(ZOO_ENVS) <= set(entries)
    for env_id, entry in entries.items():
        # The zoo imports dotted policy names; the class must be the one of the algorithm.
        assert get_class_by_name(entry["policy"]) is her_original_kwargs(algo)["policy"]
        assert entry["replay_buffer_class"] == "HerReplayBuffer" and entry["n_envs"] == (2 if algo in ("ddpg", "td3") else 1)
        assert entry["monitor_kwargs"] == {"info_keywords": ("is_success",)}
        assert entry["callback"] == [{"sb3_vds.VDSCallback": sb3_vds.zoo.VDS_KWARGS}]
        assert entry["train_freq"][0] == entry["learning_starts"] == (100 if env_id.startswith("HandManipulate") else 50)
    # Fresh dicts on every call, inner ones too: the zoo edits the entry it reads.
    entries["MazeA-v0"]["policy_kwargs"]["net_arch"] = [1]
    entries["MazeA-v0"]["callback"][0]["sb3_vds.VDSCallback"]["n_candidates"] = 1
    fresh = sb3_vds.zoo.zoo_hyperparams(algo)
    assert fresh["MazeA-v0"]["policy_kwargs"]["net_arch"] != [1]
    assert fresh["MazeA-v0"]["callback"] == [{"sb3_vds.VDSCallback": sb3_vds.zoo.VDS_KWARGS}]
    assert sb3_vds.zoo.VDS_KWARGS.get("n_candidates") != 1  # the module's own settings untouched


def test_the_conf_file_names_the_curriculum(monkeypatch):
    import importlib

    monkeypatch.setattr(sys, "argv", ["train.py", "--algo", "ddpg", "--env", "MazeB-v0"])
    callbacks = {}
    for curriculum in ("vds", "uniform", "mega", "omega"):
        entry = importlib.import_module(f"sb3_vds.zoo.{curriculum}").hyperparams["MazeB-v0"]
        callbacks[curriculum] = entry.get("callback")
        # Everything but the callback is the same as sb3_vds.zoo's (VDS).
        assert {key: value for key, value in entry.items() if key != "callback"} == {
            key: value for key, value in sb3_vds.zoo.hyperparams["MazeB-v0"].items() if key != "callback"
        }
    assert callbacks == {
        "vds": [{"sb3_vds.VDSCallback": sb3_vds.zoo.VDS_KWARGS}],
        "uniform": None,
        "mega": [{"sb3_vds.MEGACallback": {}}],
        "omega": [{"sb3_vds.MEGACallback": {"omega": True}}],
    }
    with pytest.raises(ValueError, match="unknown curriculum 'her'"):
        sb3_vds.zoo.zoo_hyperparams("ddpg", curriculum="her")
    with pytest.raises(AttributeError, match=r"sb3_vds\.zoo\.mega' has no attribute 'hyperparameters'"):
        importlib.import_module("sb3_vds.zoo.mega").hyperparameters  # noqa: B018


def test_zoo_cli_trains_with_omega(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    arguments = zoo_arguments("ddpg", "MazeA-v0", tmp_path, conf="sb3_vds.zoo.omega")
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", *arguments], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert "sb3_vds.MEGACallback" in (tmp_path / "ddpg" / "MazeA-v0_1" / "MazeA-v0" / "config.yml").read_text()
    # OMEGA ran: the zoo's logs show its density and own-goal share under mega/ (no ensemble was trained).
    assert "| mega/" in result.stdout and "chosen_log_density" in result.stdout and "own_goal_share" in result.stdout
    assert "ensemble_updates" not in result.stdout


def test_hyperparams_follow_the_command_line(monkeypatch):
    assert sb3_vds.zoo.command_line_algo(["--env", "MazeA-v0", "--algo", "tqc", "-n", "10"]) == "tqc"
    assert sb3_vds.zoo.command_line_algo(["--algo=sac"]) == "sac"
    monkeypatch.setattr(sys, "argv", ["train.py", "--algo", "td3", "--env", "MazeA-v0"])
    assert sb3_vds.zoo.hyperparams["MazeA-v0"]["policy"] == "sb3_vds.her.policies.HerTD3Policy"
    monkeypatch.setattr(sys, "argv", ["train.py", "--env", "MazeA-v0"])  # the zoo's default algo, ppo
    with pytest.raises(ValueError, match="--algo"):
        sb3_vds.zoo.hyperparams  # noqa: B018


def test_goal_curriculum_is_uniform_and_seeded():
    goals = []
    for seed in (3, 3, 4):
        curriculum = sb3_vds.zoo.goal_curriculum(make_vec_env("MazeA-v0", n_envs=2, seed=seed))
        assert isinstance(curriculum.curriculum, UniformCurriculum) and curriculum.n_candidates == 1
        goals.append(curriculum.reset()["desired_goal"])
    np.testing.assert_array_equal(goals[0], goals[1])
    assert not np.array_equal(goals[0], goals[2])


def test_zoo_cli_trains_with_vds(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "rl_zoo3.train", *zoo_arguments("ddpg", "MazeA-v0", tmp_path)]
    result = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    run_dir = tmp_path / "ddpg" / "MazeA-v0_1"
    assert (run_dir / "MazeA-v0.zip").is_file()
    assert "sb3_vds.VDSCallback" in (run_dir / "MazeA-v0" / "config.yml").read_text()
    # Success per training episode in the monitor files.
    for rank in (0, 1):
        with open(run_dir / f"{rank}.monitor.csv") as file:
            next(file)  # the JSON header line
            rows = list(csv.DictReader(file))
        assert rows and "is_success" in rows[0]
    # The VDS callback ran: the ensemble trained and the curriculum logged its goals.
    updates = [int(line.split("|")[2]) for line in result.stdout.splitlines() if "ensemble_updates" in line]
    assert updates and updates[-1] > 0
    assert "disagreement_mean" in result.stdout
    assert "Success rate:" in result.stdout  # the zoo's evaluation ran
    assert np.load(run_dir / "evaluations.npz")["successes"].shape == (2, 2)


@pytest.mark.parametrize(
    "env_id, steps, packages",
    [("PointMaze_UMaze-v3", 700, ("sb3_vds",)), ("PandaReach-v3", 300, ("sb3_vds", "panda_gym"))],
)
def test_zoo_trains_goal_envs_sb3_vds_does_not_ship(env_id, steps, packages, tmp_path):
    # No entry of their own: the conf's fallback for any goal env (T and learning_starts from the env's spec).
    importlib.import_module(packages[-1])  # pinned by the tests extra: never skipped
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    arguments = zoo_arguments("ddpg", env_id, tmp_path, n_timesteps=steps, packages=packages)
    arguments[arguments.index("--eval-freq") + 1] = str(steps)
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", *arguments], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert (tmp_path / "ddpg" / f"{env_id}_1" / f"{env_id}.zip").is_file()
    updates = [int(line.split("|")[2]) for line in result.stdout.splitlines() if "ensemble_updates" in line]
    assert updates and updates[-1] > 0
    # panda-gym's envs run under SeededResets (the conf's env_wrapper), so nothing warns of their reseeding.
    assert "reseed from OS entropy" not in result.stderr


def test_vds_drives_the_training_env_only(tmp_path, monkeypatch):
    import rl_zoo3.train as rl_zoo3_train

    captured = {}
    original_learn = rl_zoo3_train.ExperimentManager.learn

    def learn(self, model):
        captured.update(manager=self, model=model)
        original_learn(self, model)

    monkeypatch.setattr(rl_zoo3_train.ExperimentManager, "learn", learn)
    monkeypatch.setattr(sys, "argv", ["train.py", *zoo_arguments("ddpg", "MazeA-v0", tmp_path, n_timesteps=200)])
    rl_zoo3_train.train()

    model, callbacks = captured["model"], captured["manager"].callbacks
    vds = callbacks[0]  # the zoo calls on_training_end() of this one a second time: it did not break
    assert isinstance(vds, VDSCallback) and vds.n_ensemble_updates > 0
    train_curriculum = find_curriculum(model.get_env())
    assert vds.goal_env is train_curriculum and train_curriculum.curriculum is vds.curriculum
    assert isinstance(vds.curriculum, VDSCurriculum) and train_curriculum.n_candidates == 1000
    (eval_callback,) = [callback for callback in callbacks if isinstance(callback, EvalCallback)]
    eval_curriculum = find_curriculum(eval_callback.eval_env)
    assert eval_curriculum is not train_curriculum
    # The eval env, wrapped too by the zoo, stayed on the env's own goal distribution.
    assert isinstance(eval_curriculum.curriculum, UniformCurriculum) and eval_curriculum.n_candidates == 1
    assert len(eval_curriculum.chosen_goals) >= 2
