"""Bad input to the public Python API and to ``python -m sb3_vds.plot``: every row must fail (or warn) at once
with one line that names the option or file and says what to do; each row checks the message's key words."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any
from unittest import mock

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import tiny_ddpg_her
from stable_baselines3 import DDPG, PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.common.random_state import get_random_state
from sb3_vds.curricula.base import UniformCurriculum
from sb3_vds.curricula.state import STATE_ENTRY
from sb3_vds.curricula.vds.curriculum import VDSCurriculum
from sb3_vds.curricula.vds.ensemble import QEnsemble
from sb3_vds.envs import MazeEnv
from sb3_vds.envs.maze import cell_to_position, cell_to_position32, position_to_cell
from sb3_vds.plot import main as plot_main
from sb3_vds.plot import plot_runs

TINY_VDS = dict(ensemble_size=3, n_candidates=16, hidden_sizes=(16,), batch_size=16, updates_per_step=1.0)


def tiny_model(env: Any, **kwargs: Any) -> DDPG:
    """DDPG+HER with a 16-unit net and training every 50 steps: a few hundred steps take a fraction of a second."""
    return DDPG(env=env, seed=0, **tiny_ddpg_her(**kwargs))


def curriculum(env_id: str = "MazeA-v0", n_envs: int = 2, **kwargs: Any) -> VecGoalCurriculum:
    return VecGoalCurriculum(make_vec_env(env_id, n_envs=n_envs, seed=0), **kwargs)


class _GoalShapesDiffer(gym.Env):
    """A goal env whose achieved goal has 3 entries and whose desired goal has 2."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-1, 1, (2,)),
                "achieved_goal": gym.spaces.Box(-1, 1, (3,)),
                "desired_goal": gym.spaces.Box(-1, 1, (2,)),
            }
        )
        self.action_space = gym.spaces.Box(-1, 1, (2,))
        self.goal = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        return self.observation_space.sample(), 0.0, False, False, {}


@pytest.fixture(scope="module")
def saved(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """A MazeB-v0 model (2 envs) with its VDS state, and damaged copies of it."""
    root = tmp_path_factory.mktemp("saved")
    model = tiny_model(curriculum("MazeB-v0"))
    callback = VDSCallback(**TINY_VDS)
    model.learn(200, callback=callback)
    path = str(root / "mazeb.zip")
    model.save(path)
    callback.save(path)
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}

    def variant(name: str, state_bytes: bytes | None) -> str:
        target = str(root / name)
        with zipfile.ZipFile(target, "w") as archive:
            for entry, data in entries.items():
                if entry != STATE_ENTRY:
                    archive.writestr(entry, data)
            if state_bytes is not None:
                archive.writestr(STATE_ENTRY, state_bytes)
        return target

    state = th.load(io.BytesIO(entries[STATE_ENTRY]), weights_only=False)
    mislabelled, legacy = io.BytesIO(), io.BytesIO()
    th.save({**state, "config": {**state["config"], "hidden_sizes": (32,)}}, mislabelled)
    th.save({key: value for key, value in state.items() if key != "env"}, legacy)
    incomplete = io.BytesIO()
    th.save({"config": {"ensemble_size": 3}}, incomplete)
    truncated = str(root / "truncated.zip")
    with open(path, "rb") as source, open(truncated, "wb") as target:
        data = source.read()
        target.write(data[: len(data) // 2])
    return SimpleNamespace(
        path=path,
        plain=variant("plain.zip", None),
        corrupt=variant("corrupt.zip", entries[STATE_ENTRY][:200]),
        incomplete=variant("incomplete.zip", incomplete.getvalue()),
        mislabelled=variant("mislabelled.zip", mislabelled.getvalue()),
        legacy=variant("legacy.zip", legacy.getvalue()),
        truncated=truncated,
        missing=str(root / "missing.zip"),
    )


def _load_into(env_id: str, n_envs: int) -> Callable[[SimpleNamespace], Any]:
    def run(saved: SimpleNamespace) -> Any:
        return VDSCallback.load(saved.path, model=tiny_model(curriculum(env_id, n_envs)))

    return run


def _set_attribute_later(saved: SimpleNamespace) -> None:
    curriculum().n_candidates = -3  # type: ignore[misc]  # the curriculum is built once: N is read-only


def _callback_on(env_factory: Callable[[], Any], algo: Callable[..., Any] = tiny_model) -> Callable[[SimpleNamespace], Any]:
    def run(saved: SimpleNamespace) -> Any:
        return algo(env_factory()).learn(10, callback=VDSCallback(**TINY_VDS))

    return run


def _ppo(env: Any) -> PPO:
    return PPO("MultiInputPolicy", env, n_steps=32, batch_size=32, policy_kwargs=dict(net_arch=[16]))


def _diverging_ensemble(saved: SimpleNamespace) -> None:
    # Whatever drives the TD loss to NaN (a too large learning rate, NaN observations), training stops.
    with mock.patch.object(QEnsemble, "train_steps", lambda self, batches, n_steps, policy=None: ([math.nan] * n_steps, 0.0)):
        tiny_model(curriculum()).learn(200, callback=VDSCallback(**TINY_VDS))


def _save_before_model_save(saved: SimpleNamespace) -> None:
    model = tiny_model(curriculum())
    callback = VDSCallback(**TINY_VDS)
    model.learn(110, callback=callback)
    callback.save(os.path.join(os.path.dirname(saved.path), "never_saved"))


def _set_env_to_plain_vec_env(saved: SimpleNamespace) -> None:
    model = tiny_model(curriculum())
    callback = VDSCallback(**TINY_VDS)
    model.learn(100, callback=callback)
    model.set_env(make_vec_env("MazeA-v0", n_envs=2))
    model.learn(100, callback=callback, reset_num_timesteps=False)


def _set_env_then_learn(saved: SimpleNamespace) -> None:
    model = tiny_model(curriculum())
    callback = VDSCallback(**TINY_VDS)
    model.learn(100, callback=callback)
    model.set_env(curriculum())
    model.learn(100, callback=callback, reset_num_timesteps=False)


@dataclass
class Case:
    """One bad input: what to run, the exception (or warning) class, and a regex on its message."""

    name: str
    run: Callable[[SimpleNamespace], Any]
    error: type[BaseException]
    match: str
    warns: bool = False


API_CASES = [
    # VecGoalCurriculum
    Case(
        "curriculum-of-a-gym-env",
        lambda s: VecGoalCurriculum(gym.make("MazeA-v0")),
        TypeError,
        r"VecGoalCurriculum wraps a vec env, got \w*TimeLimit: use VecGoalCurriculum\(make_vec_env",
    ),
    Case("curriculum-box-observations", lambda s: VecGoalCurriculum(make_vec_env("Pendulum-v1")), ValueError, r"Dict obs"),
    Case(
        "curriculum-goal-sizes-differ",
        lambda s: VecGoalCurriculum(DummyVecEnv([_GoalShapesDiffer]), proposer=lambda env, n, rng: np.zeros((n, 2))),
        ValueError,
        r"achieved_goal and desired_goal of one shape.*got \(3,\) and \(2,\)",
    ),
    Case(
        "curriculum-n_candidates-string",
        lambda s: curriculum(n_candidates="10"),
        TypeError,
        r"VecGoalCurriculum: n_candidates must be an integer >= 1, got '10' \(str\): pass e\.g\. n_candidates=1000",
    ),
    Case(
        "curriculum-n_candidates-fraction",
        lambda s: curriculum(n_candidates=2.5),
        TypeError,
        r"n_candidates must be an integer >= 1, got 2\.5 \(float\)",
    ),
    Case(
        "curriculum-n_candidates-zero",
        lambda s: curriculum(n_candidates=0),
        ValueError,
        r"n_candidates must be at least 1, got 0",
    ),
    Case("curriculum-n_candidates-set-later", _set_attribute_later, AttributeError, r"has no setter"),
    Case(
        "curriculum-not-a-curriculum",
        lambda s: curriculum(curriculum="vds"),
        TypeError,
        r"curriculum must be a sb3_vds.curricula.base.Curriculum .*pass callback=VDSCallback\(\) to model.learn",
    ),
    Case(
        "curriculum-proposer-not-callable",
        lambda s: curriculum(proposer=[0.0, 0.0]),
        TypeError,
        r"proposer must be a callable fn\(env, n, rng\)",
    ),
    Case("curriculum-seed-string", lambda s: curriculum(seed="0"), TypeError, r"VecGoalCurriculum: seed must be an integer"),
    Case(
        "curriculum-inside-vecnormalize",
        lambda s: VecGoalCurriculum(VecNormalize(make_vec_env("MazeA-v0"))),
        ValueError,
        r"must wrap the env before VecNormalize",
    ),
    # VDSCallback settings
    Case(
        "callback-one-member",
        lambda s: VDSCallback(ensemble_size=1),
        ValueError,
        r"at least 2 members.*disagreement='uniform'",
    ),
    Case(
        "callback-ensemble_size-float",
        lambda s: VDSCallback(ensemble_size=3.0),
        TypeError,
        r"VDSCallback: ensemble_size must be an integer",
    ),
    Case(
        "callback-n_candidates-string",
        lambda s: VDSCallback(n_candidates="10"),
        TypeError,
        r"VDSCallback: n_candidates must be an integer >= 1, got '10'",
    ),
    Case("callback-n_candidates-fraction", lambda s: VDSCallback(n_candidates=2.5), TypeError, r"n_candidates .* got 2\.5"),
    Case(
        "callback-n_candidates-zero",
        lambda s: VDSCallback(n_candidates=0),
        ValueError,
        r"VDSCallback: n_candidates must be at least 1, got 0: pass e\.g\. n_candidates=1000",
    ),
    Case(
        "callback-unknown-disagreement", lambda s: VDSCallback(disagreement="cube"), ValueError, r"Unknown disagreement.*'std'"
    ),
    Case(
        "callback-hidden_sizes-int", lambda s: VDSCallback(hidden_sizes=64), TypeError, r"hidden_sizes must be a non-empty seq"
    ),
    Case(
        "callback-hidden_sizes-zero",
        lambda s: VDSCallback(hidden_sizes=(64, 0)),
        ValueError,
        r"hidden_sizes must be positive integer layer sizes, got \(64, 0\)",
    ),
    Case("callback-batch_size-zero", lambda s: VDSCallback(batch_size=0), ValueError, r"batch_size must be at least 1, got 0"),
    Case(
        "callback-updates_per_step-nan",
        lambda s: VDSCallback(updates_per_step=math.nan),
        ValueError,
        r"updates_per_step must be a finite number in \[0, inf\).*got nan: pass e\.g\. updates_per_step=0\.5",
    ),
    Case(
        "callback-updates_per_step-negative", lambda s: VDSCallback(updates_per_step=-1), ValueError, r"updates_per_step .* -1"
    ),
    Case(
        "callback-learning_rate-negative",
        lambda s: VDSCallback(learning_rate=-1),
        ValueError,
        r"learning_rate must be a finite number in \(0, inf\), got -1: pass e\.g\. learning_rate=0\.001",
    ),
    Case(
        "callback-learning_rate-string", lambda s: VDSCallback(learning_rate="1e-3"), TypeError, r"learning_rate must be a num"
    ),
    Case(
        "callback-tau-above-one",
        lambda s: VDSCallback(tau=5.0),
        ValueError,
        r"tau must be a finite number in \(0, 1\] \(Polyak.*got 5\.0: pass e\.g\. tau=0\.05",
    ),
    Case("callback-tau-zero", lambda s: VDSCallback(tau=0.0), ValueError, r"tau must be a finite number in \(0, 1\]"),
    Case("callback-relabel-string", lambda s: VDSCallback(relabel="yes"), TypeError, r"relabel must be True or False"),
    # VDSCallback in training
    Case(
        "callback-on-ppo", _callback_on(curriculum, _ppo), TypeError, r"supports the off-policy actor-critics DDPG, TD3, SAC"
    ),
    Case(
        "callback-without-curriculum",
        _callback_on(lambda: make_vec_env("MazeA-v0", n_envs=2)),
        ValueError,
        r"needs the model's env to be wrapped in VecGoalCurriculum: env = VecGoalCurriculum\(make_vec_env",
    ),
    Case(
        "random-state-without-curriculum",
        lambda s: get_random_state(tiny_model(make_vec_env("MazeA-v0", n_envs=2)), None),
        ValueError,
        r"get_random_state needs the model's env to be wrapped in VecGoalCurriculum: env = VecGoalCurriculum\(",
    ),
    Case(
        "callback-vecnormalize-of-observations",
        _callback_on(lambda: VecNormalize(curriculum(), norm_reward=False)),
        ValueError,
        r"VecNormalize\(\.\.\., norm_obs=False\)",
    ),
    Case(
        "callback-ensemble-diverges",
        _diverging_ensemble,
        RuntimeError,
        r"ensemble diverged \(TD loss nan at update 1\).*lower learning_rate \(now 0\.001\) or tau \(now 0\.05\)",
    ),
    Case(
        "callback-set_env-to-a-plain-vec-env",
        _set_env_to_plain_vec_env,
        ValueError,
        r"needs the model's env to be wrapped in VecGoalCurriculum",
    ),
    Case(
        "callback-set_env-follows-the-new-curriculum",
        _set_env_then_learn,
        UserWarning,
        r"model's env changed \(model\.set_env\): the VDS curriculum now chooses the new VecGoalCurriculum",
        warns=True,
    ),
    # Save and load
    Case(
        "state-before-training", lambda s: VDSCallback().get_state(), RuntimeError, r"no state before training.*model\.learn"
    ),
    Case(
        "save-before-model-save",
        _save_before_model_save,
        FileNotFoundError,
        r"never_saved\.zip does not exist: call model\.save",
    ),
    Case("load-missing-file", lambda s: VDSCallback.load(s.missing), FileNotFoundError, r"missing\.zip does not exist"),
    Case("load-without-state", lambda s: VDSCallback.load(s.plain), ValueError, r"plain\.zip holds no VDS state"),
    Case(
        "load-truncated-zip",
        lambda s: VDSCallback.load(s.truncated),
        ValueError,
        r"truncated\.zip is not a readable model zip.*truncated or corrupt",
    ),
    Case(
        "load-corrupt-state",
        lambda s: VDSCallback.load(s.corrupt),
        ValueError,
        r"corrupt\.zip: its VDS state vds_curriculum\.pt is truncated or corrupt.*save it again",
    ),
    Case(
        "load-incomplete-state",
        lambda s: VDSCallback.load(s.incomplete),
        ValueError,
        r"incomplete\.zip: its VDS state vds_curriculum\.pt lacks \['ensemble'",
    ),
    Case(
        "load-other-ensemble_size",
        lambda s: VDSCallback.load(s.path, ensemble_size=5),
        ValueError,
        r"ensemble_size=5 differs from the saved ensemble's 3 in .*mazeb\.zip",
    ),
    Case(
        "load-other-hidden_sizes",
        lambda s: VDSCallback.load(s.path, hidden_sizes=(32,)),
        ValueError,
        r"hidden_sizes=\(32,\) differs from the saved ensemble's \(16,\)",
    ),
    Case(
        "load-weights-of-another-shape",
        lambda s: VDSCallback.load(s.mislabelled, model=tiny_model(curriculum("MazeB-v0"))),
        ValueError,
        r"The VDS state of .*mislabelled\.zip does not fit this model's ensemble \(.*size mismatch.*\): load it into a model",
    ),
    Case("load-unknown-setting", lambda s: VDSCallback.load(s.path, taus=0.1), TypeError, r"unknown settings \['taus'\]"),
    Case(
        "load-bad-override",
        lambda s: VDSCallback.load(s.path, tau=5.0),
        ValueError,
        r"tau must be a finite number in \(0, 1\]",
    ),
    Case(
        "load-into-another-env",
        _load_into("MazeA-v0", 4),
        ValueError,
        r"mazeb\.zip was saved on MazeB-v0, the model's env is MazeA-v0: .*make_vec_env\('MazeB-v0', n_envs=2\)",
    ),
    Case(
        "load-with-other-number-of-envs",
        _load_into("MazeB-v0", 4),
        UserWarning,
        r"saved with 2 envs, the model's env has 4: the ensemble and the generators go on",
        warns=True,
    ),
    # The mazes
    Case("maze-unknown", lambda s: MazeEnv("MazeZ"), ValueError, r"Unknown maze 'MazeZ'; choose one of \['MazeA'"),
    Case(
        "maze-goal-in-a-wall",
        lambda s: MazeEnv("MazeA").set_goal(np.array([-0.99, -0.99])),
        ValueError,
        r"not in the free space of MazeA",
    ),
    Case("maze-goal-shape", lambda s: MazeEnv("MazeA").set_goal(np.zeros(3)), ValueError, r"finite position of shape \(2,\)"),
]


@pytest.mark.parametrize("case", API_CASES, ids=[case.name for case in API_CASES])
def test_python_api_bad_input(case: Case, saved: SimpleNamespace) -> None:
    if case.warns:
        with pytest.warns(case.error, match=case.match) as record:
            case.run(saved)
        messages = [str(warning.message) for warning in record if re.search(case.match, str(warning.message))]
    else:
        with pytest.raises(case.error, match=case.match) as info:
            case.run(saved)
        messages = [str(info.value)]
    assert len(messages) == 1 and "\n" not in messages[0], messages


def test_set_env_reattaches_the_callback_to_the_new_curriculum() -> None:
    first = curriculum()
    model = tiny_model(first)
    callback = VDSCallback(**TINY_VDS)
    model.learn(200, callback=callback)
    updates = callback.n_ensemble_updates
    second = curriculum(n_candidates=8)
    model.set_env(second)
    assert isinstance(second.curriculum, UniformCurriculum)
    with pytest.warns(UserWarning, match=r"the 2 goals it chose before .* call vds_callback\.init_callback\(model\)"):
        model.learn(200, callback=callback, reset_num_timesteps=False)
    # Plugged in: the same ensemble scores the new curriculum's goals, with the callback's N.
    assert callback.goal_env is second and second.curriculum is callback.curriculum
    assert isinstance(second.curriculum, VDSCurriculum) and second.curriculum.ensemble is callback.ensemble
    assert second.n_candidates == TINY_VDS["n_candidates"]
    assert callback.n_ensemble_updates > updates
    # The documented recipe attaches before learn() resets the env: then the first goals are scored too.
    third = curriculum()
    model.set_env(third)
    with pytest.warns(UserWarning, match=r"model's env changed") as record:
        callback.init_callback(model)
    assert "chose before" not in str(record[0].message)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*model's env changed.*")
        model.learn(100, callback=callback, reset_num_timesteps=False)
    assert third.curriculum is callback.curriculum and callback.goal_env is third


def test_chosen_goals_count_only_episodes_that_took_a_step(tmp_path: Any) -> None:
    env = curriculum()
    model = tiny_model(env)
    callback = VDSCallback(**TINY_VDS)
    # 150 vec steps of 2 envs, T = 50: 2 first goals, 2 at steps 50 and 100; the episodes begun at step 150 wait
    # for theirs, which the next rollout start chooses after training (none chosen, none pending, none counted).
    model.learn(300, callback=callback)
    assert len(env.chosen_goals) == 6 and env.pending_goals().shape == (0, 2)
    # The next learn chooses and plays them (no reset in between); those of step 200 wait again.
    model.learn(100, callback=callback, reset_num_timesteps=False)
    assert len(env.chosen_goals) == 8 and env.pending_goals().shape == (0, 2)
    # Stepped outside learn(), the waiting episodes keep the env's own goals (the observation showed them).
    with pytest.warns(UserWarning, match=r"stepped before the deferred goals were chosen"):
        env.step(np.zeros((2, 2), dtype=np.float32))
    env.step(np.zeros((2, 2), dtype=np.float32))
    assert len(env.chosen_goals) == 10
    env.reset()
    # A resume restores chosen_goals as saved; its learn() resets the envs: the pending goals are never counted.
    model.save(tmp_path / "model")
    callback.save(tmp_path / "model")
    saved_goals = list(env.chosen_goals)[:8]
    resumed_env = curriculum()
    resumed = DDPG.load(tmp_path / "model", env=resumed_env)
    restored = VDSCallback.load(tmp_path / "model", model=resumed)
    resumed_env.chosen_goals = saved_goals
    resumed.learn(100, callback=restored, reset_num_timesteps=False)
    # 8 saved, 2 from the resumed reset, none from its step 50 (waiting for the next rollout).
    assert len(resumed_env.chosen_goals) == 10 and len(resumed_env.pending_goals()) == 0


def test_maze_goals_at_cell_edges_stay_in_their_cells() -> None:
    below_one = np.nextafter(1.0, 0.0)
    offsets = np.array([[0.0, 0.5], [0.5, 0.0], [below_one, 0.5], [0.5, below_one], [below_one, below_one], [0.0, 0.0]])
    rounded_into_walls = 0
    for name in ("MazeA", "MazeB", "MazeC"):
        maze = MazeEnv(name)
        cells = np.repeat(maze.free_cells, len(offsets), axis=0)
        tiled = np.tile(offsets, (len(maze.free_cells), 1))
        goals = cell_to_position32(cells, tiled)
        assert goals.dtype == np.float32
        np.testing.assert_array_equal(position_to_cell(goals), cells)
        assert maze.is_free(goals).all()
        for goal in goals[:20]:
            maze.set_goal(goal)
        # Plain float32 rounding carries some of these into the neighbouring cell (walls included).
        rounded_into_walls += int((~maze.is_free(cell_to_position(cells, tiled).astype(np.float32))).sum())
        # sample_goals draws through the same rounding.
        rng = np.random.default_rng(3)
        expected = cell_to_position32(maze.free_cells[rng.integers(len(maze.free_cells), size=500)], rng.random((500, 2)))
        np.testing.assert_array_equal(maze.sample_goals(500, 3), expected)
    assert rounded_into_walls > 0


# The plot command -------------------------------------------------------------------------------------


def write_run(
    directory: Any,
    method: str = "ddpg+her",
    env: str = "MazeA-v0",
    seed: int | None = 0,
    steps: tuple = (5000, 10000),
    value: Any = 0.5,
    summary: str | None = None,
    columns: tuple = ("timesteps", "success_rate"),
) -> str:
    os.makedirs(directory, exist_ok=True)
    fields = {"method": method, "env": env, **({} if seed is None else {"seed": seed})}
    with open(os.path.join(directory, "summary.json"), "w") as file:
        file.write(json.dumps(fields) if summary is None else summary)
    with open(os.path.join(directory, "evaluations.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for step in steps:
            writer.writerow([step, value][: len(columns)])
    return str(directory)


def _parent_of_runs(root: Any) -> list[str]:
    write_run(root / "a" / "s0")
    write_run(root / "a" / "s1", seed=1)
    return [str(root / "a")]


def _heatmap_run(root: Any) -> list[str]:
    run = write_run(root / "run")
    os.makedirs(os.path.join(run, "heatmaps"))
    with open(os.path.join(run, "heatmaps", "step_5000.npz"), "wb") as file:
        file.write(b"not an npz")
    return [run, "--heatmaps"]


PLOT_CASES: list[tuple[str, Callable[[Any], list[str]], str]] = [
    ("dir-without-runs", lambda root: [str(root)], r"holds no run \(no summary\.json and evaluations\.csv\)"),
    (
        "parent-of-runs",
        lambda root: _parent_of_runs(root),
        r"a holds no run .*subdirectories hold 2 run\(s\): pass those, e\.g\. .*a/\*",
    ),
    ("missing-dir", lambda root: [str(root / "nope")], r"nope is not a directory"),
    ("corrupt-json", lambda root: [write_run(root / "r", summary="{bad")], r"summary\.json is not valid JSON \(.*line 1"),
    ("summary-not-an-object", lambda root: [write_run(root / "r", summary="[1, 2]")], r"summary\.json holds a list"),
    ("summary-without-method", lambda root: [write_run(root / "r", summary='{"env": "MazeA-v0"}')], r"has no 'method' name"),
    (
        "csv-missing-column",
        lambda root: [write_run(root / "r", columns=("timesteps",))],
        r"lacks the columns \['success_rate'\]",
    ),
    (
        "csv-non-numeric",
        lambda root: [write_run(root / "r", value="abc")],
        r"evaluations\.csv, line 2: .*'abc' are not both numbers",
    ),
    (
        "csv-rate-out-of-range",
        lambda root: [write_run(root / "r", value=1.5)],
        r"success_rate='1\.5' is not a rate in \[0, 1\]",
    ),
    ("csv-rate-nan", lambda root: [write_run(root / "r", value="nan")], r"success_rate='nan' is not a rate"),
    ("csv-fractional-step", lambda root: [write_run(root / "r", steps=(2.5,))], r"timesteps='2\.5' is not a step count"),
    (
        "same-seed-twice",
        lambda root: [write_run(root / "a"), write_run(root / "b")],
        r"a and .*b are both seed 0 of ddpg\+her on MazeA-v0: .*one directory per seed",
    ),
    (
        "no-common-step",
        lambda root: [write_run(root / "a", steps=(5000,)), write_run(root / "b", seed=1, steps=(7000,))],
        r"2 runs of ddpg\+her on MazeA-v0 share no evaluation step \(.*5000\.\.5000.*7000\.\.7000\)",
    ),
    ("no-evaluations-yet", lambda root: [write_run(root / "r", steps=())], r"No run directory with evaluations"),
    (
        "unwritable-output",
        lambda root: [write_run(root / "r"), "-o", str(root / "r" / "summary.json" / "out.png")],
        r"-o .*out\.png: cannot write it \(.*\): pass a writable path with -o",
    ),
    (
        "unknown-image-format",
        lambda root: [write_run(root / "r"), "-o", str(root / "out.xyz")],
        r"name the image \.png, \.pdf",
    ),
    ("corrupt-heatmap", _heatmap_run, r"step_5000\.npz is not a readable heatmap file"),
]


@pytest.mark.parametrize("build, match", [case[1:] for case in PLOT_CASES], ids=[case[0] for case in PLOT_CASES])
def test_plot_command_bad_input(build: Callable[[Any], list[str]], match: str, tmp_path: Any, capsys: Any) -> None:
    argv = build(tmp_path)
    if "-o" not in argv:
        argv += ["-o", str(tmp_path / "plot.png")]
    assert plot_main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m sb3_vds.plot: error: "), err
    assert re.search(match, lines[0]), lines[0]


def test_plot_debug_shows_the_traceback(tmp_path: Any, capsys: Any) -> None:
    assert plot_main([str(tmp_path), "-o", str(tmp_path / "plot.png"), "--debug"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "PlotError" in err and err.strip().splitlines()[-1].endswith("python -m sb3_vds.train.")


def test_plot_counts_a_run_named_twice_once(tmp_path: Any) -> None:
    runs = [write_run(tmp_path / "a", value=0.2), write_run(tmp_path / "b", seed=1, value=0.6)]
    once = plot_runs(runs, str(tmp_path / "once.png"))
    twice = plot_runs([*runs, runs[0], os.path.join(runs[0], "")], str(tmp_path / "twice.png"))
    np.testing.assert_allclose(once["ddpg+her"]["mean"], [0.4, 0.4])
    np.testing.assert_allclose(twice["ddpg+her"]["mean"], once["ddpg+her"]["mean"])


def test_states_saved_before_the_env_was_recorded_still_load(saved: SimpleNamespace) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        restored = VDSCallback.load(saved.legacy, model=tiny_model(curriculum("MazeA-v0", n_envs=4)))
    assert restored.n_ensemble_updates > 0 and restored.curriculum is not None


def test_a_numpy_bool_is_a_bool_and_a_string_is_not():
    from sb3_vds import MEGACallback

    # A flag read from an array or a config file parsed by numpy is np.bool_ (named "bool" under numpy 2).
    assert VDSCallback(clip_return=np.False_).clip_return is False
    assert MEGACallback(omega=np.True_).omega is True
    with pytest.raises(TypeError, match=r"VDSCallback: clip_return must be True or False, got 'no' \(str\)"):
        VDSCallback(clip_return="no")
