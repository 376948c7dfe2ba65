"""A fifth curriculum is one module and one registration: the documentation's "random achieved goal" trains,
logs, saves and resumes like the built-in ones, in Python and on the command line."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, TINY_CLI, TINY_POLICY, cli_refusal, read_rows, tiny_ddpg_her
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import VecGoalCurriculum
from sb3_vds.curricula import registry
from sb3_vds.curricula.base import Curriculum, GoalChoice, Selection
from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.tools.naming import Method, format_method

PAGE = os.path.join(ROOT, "docs", "guide", "writing_a_curriculum.md")


def _curriculum_module() -> str:
    with open(PAGE) as file:
        return re.findall(r"```python\n(.*?)```", file.read(), flags=re.S)[0]


@pytest.fixture
def achieved(monkeypatch):
    """The documentation's curriculum, registered for this test only."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    namespace: dict = {}
    exec(compile(_curriculum_module(), PAGE, "exec"), namespace)
    return namespace


def _buffer_goals(model):
    buffer = model.replay_buffer
    return buffer.next_observations["achieved_goal"][: buffer.pos].reshape(-1, 2)


def test_the_documented_curriculum_chooses_achieved_goals_and_logs_them(achieved, tmp_path):
    assert "achieved" in registry.curriculum_names() and format_method(Method(curriculum="achieved")) == "ddpg+her+achieved"
    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0))
    model = DDPG(env=env, seed=0, **tiny_ddpg_her(buffer_size=5_000))
    callback = registry.make_curriculum_callback("achieved")
    assert isinstance(callback, achieved["AchievedGoalCallback"])
    model.learn(400, callback=callback)
    assert env.curriculum is callback.curriculum and env.curriculum.deferred
    goals = np.array(env.chosen_goals)
    # The 2 first goals are the env's own (an empty buffer); every later one is an achieved goal of the buffer.
    stored = _buffer_goals(model)
    assert len(goals) == 2 + 2 * 3
    assert all(np.any(np.all(np.isclose(stored, goal), axis=1)) for goal in goals[2:])
    assert model.logger.name_to_value["achievedgoal/from_buffer"] == 1.0
    # Saved with the model and restored: the same goal stream goes on.
    path = tmp_path / "model"
    model.save(path)
    callback.save(path)
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = DDPG.load(path, env=VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0)))
    loaded.load_replay_buffer(tmp_path / "buffer")
    restored = achieved["AchievedGoalCallback"].load(path, model=loaded)
    assert loaded.get_env().get_curriculum_state() == env.get_curriculum_state()
    loaded.learn(100, callback=restored, reset_num_timesteps=False)
    assert restored.curriculum is loaded.get_env().curriculum


def test_the_documented_curriculum_on_the_command_line(tmp_path, capsys):
    module = tmp_path / "my_curriculum.py"
    module.write_text(_curriculum_module())
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, str(tmp_path)]), "OMP_NUM_THREADS": "1"}
    log_dir = tmp_path / "run"
    command = [sys.executable, "-m", "sb3_vds.train", "--env", "MazeA-v0", "--gym-packages", "my_curriculum"]
    command += ["--curriculum", "achieved", "--timesteps", "300", "--eval-freq", "100", "--log-dir", str(log_dir)]
    result = subprocess.run([*command, *TINY_CLI, *TINY_POLICY], env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert [int(row["timesteps"]) for row in read_rows(log_dir / "evaluations.csv")] == [100, 200, 300]
    # Resumed to a larger budget from its checkpoint, the same run.
    more = [arg if arg != "300" else "500" for arg in command] + ["--resume"]
    result = subprocess.run([*more, *TINY_CLI, *TINY_POLICY], env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert [int(row["timesteps"]) for row in read_rows(log_dir / "evaluations.csv")] == [100, 200, 300, 400, 500]
    # Without the module that registers it, the name is refused with the fix (the CLI's main in this process, which
    # has not imported my_curriculum: argparse's exit status 2 and message).
    assert "achieved" not in registry._REGISTRY
    stderr = cli_refusal(["--curriculum", "achieved", "--log-dir", str(tmp_path / "other")], capsys)
    assert "--curriculum achieved: unknown curriculum" in stderr and "register_curriculum" in stderr


class _Nothing(Curriculum):
    def select(self, choice: GoalChoice, candidates: np.ndarray, rng: np.random.Generator) -> Selection:
        return Selection(np.zeros(choice.n_envs, dtype=np.int64), {})


class _NothingCallback(CurriculumCallback):
    def _setup(self, model):
        return _Nothing(n_candidates=4)


def test_registration_refuses_what_a_method_name_cannot_spell(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    for name in ("Bad", "two-words", "her", "", "9lives"):
        with pytest.raises(ValueError, match="cannot name a curriculum"):
            registry.register_curriculum(name, _NothingCallback)
    with pytest.raises(ValueError, match="'vds' is registered already; pass replace=True"):
        registry.register_curriculum("vds", _NothingCallback)
    with pytest.raises(TypeError, match="must be a CurriculumCallback subclass"):
        registry.register_curriculum("nothing", object)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"Unknown curriculum 'nothing': use one of \['uniform', 'vds', 'mega', 'omega'\]"):
        registry.make_curriculum_callback("nothing")
    registry.register_curriculum("nothing", _NothingCallback)
    assert isinstance(registry.make_curriculum_callback("nothing"), _NothingCallback)
    assert registry.make_curriculum_callback("uniform") is None
    assert registry.make_curriculum_callback("omega").omega
    # The class's names follow it: its state entry in the model's zip, its log prefix.
    assert _NothingCallback.STATE_ENTRY == "_nothing_curriculum.pt" and _NothingCallback.LOG_PREFIX == "_nothing"


def test_a_curriculum_registered_without_a_callback_trains_and_resumes(tmp_path, monkeypatch):
    from sb3_vds import train

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    registry.register_curriculum("envgoals", None)  # the env's own goals under another name, nothing to save
    log_dir = str(tmp_path / "run")
    command = [
        "--env",
        "MazeA-v0",
        "--curriculum",
        "envgoals",
        "--eval-freq",
        "100",
        "--log-dir",
        log_dir,
        *TINY_CLI,
        *TINY_POLICY,
    ]
    assert train.main([*command, "--timesteps", "200"]) == 0
    assert train.main([*command, "--timesteps", "300", "--resume"]) == 0
    assert [int(row["timesteps"]) for row in read_rows(os.path.join(log_dir, "evaluations.csv"))] == [100, 200, 300]
