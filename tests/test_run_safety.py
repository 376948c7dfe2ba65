"""Runs that hold: state files that cannot run code, temporary files that never follow links, one process per run
directory, a resume that is the same run, ``--overwrite`` that removes only the run's files, and a user env's
reward of the wrong shape. (Signals, full disks and a concurrent ``--resume`` in real processes:
``tests/test_fault_injection.py``.)"""

from __future__ import annotations

import io
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import ROOT, TINY_CLI, TINY_NETS, TINY_POLICY, read_rows, stopping_child, wait_for_line
from stable_baselines3.common.vec_env import DummyVecEnv

from benchmarks.fault_injection import paused
from sb3_vds import VDSCallback, VecGoalCurriculum, train
from sb3_vds.common.data_files import from_json_data, load_legacy_pickle, to_json_data
from sb3_vds.tools.run_dir import (
    LEGACY_RANDOM_STATE_FILE,
    RANDOM_STATE_FILE,
    RunDirectory,
    RunLock,
    atomic_write_json,
    file_digest,
)

UNIFORM = ["--env", "MazeA-v0", "--curriculum", "uniform", "--timesteps", "200", "--eval-freq", "100", *TINY_CLI, *TINY_POLICY]
VDS = ["--env", "MazeA-v0", "--curriculum", "vds", "--timesteps", "200", "--eval-freq", "100", *TINY_CLI, *TINY_NETS]


class _Payload:
    """What a crafted pickle holds: unpickling it creates the directory ``marker``."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self) -> Any:
        return (os.mkdir, (self.marker,))


@pytest.fixture(scope="module")
def vds_run(tmp_path_factory: Any) -> str:
    log_dir = str(tmp_path_factory.mktemp("vds") / "run")
    assert train.main([*VDS, "--log-dir", log_dir]) == 0
    return log_dir


def _record_file(log_dir: str, old: str, new: str) -> None:
    """Make the checkpoint's meta.json list ``new`` (as it is now on disk) in place of ``old``."""
    path = os.path.join(log_dir, "checkpoint", "meta.json")
    with open(path) as file:
        meta = json.load(file)
    del meta["files"][old]
    file_path = os.path.join(log_dir, "checkpoint", new)
    meta["files"][new] = {"bytes": os.path.getsize(file_path), "sha256": file_digest(file_path)}
    with open(path, "w") as file:
        json.dump(meta, file)


def test_random_streams_are_json_and_a_legacy_pickle_of_data_still_resumes(vds_run: str, tmp_path: Any) -> None:
    log_dir = str(tmp_path / "run")
    shutil.copytree(vds_run, log_dir)
    checkpoint = os.path.join(log_dir, "checkpoint")
    with open(os.path.join(checkpoint, RANDOM_STATE_FILE)) as file:
        state = from_json_data(json.load(file))
    assert isinstance(state["numpy"], tuple) and state["numpy"][1].dtype == np.uint32
    assert isinstance(state["torch"], th.Tensor) and state["torch"].dtype == th.uint8
    # What sb3_vds 0.5 wrote: the same streams, pickled. Read through the allow-list, they are the same values.
    with open(os.path.join(checkpoint, LEGACY_RANDOM_STATE_FILE), "wb") as file:
        pickle.dump(state, file)
    with open(os.path.join(checkpoint, LEGACY_RANDOM_STATE_FILE), "rb") as file:
        legacy = load_legacy_pickle(file)
    assert json.dumps(to_json_data(legacy)) == json.dumps(to_json_data(state))
    os.remove(os.path.join(checkpoint, RANDOM_STATE_FILE))
    _record_file(log_dir, RANDOM_STATE_FILE, LEGACY_RANDOM_STATE_FILE)
    assert train.main([*VDS, "--timesteps", "300", "--log-dir", log_dir, "--resume"]) == 0
    assert [int(row["timesteps"]) for row in read_rows(os.path.join(log_dir, "evaluations.csv"))] == [100, 200, 300]


def test_a_crafted_random_state_pickle_does_not_run_code(vds_run: str, tmp_path: Any, capfd: Any) -> None:
    log_dir = str(tmp_path / "run")
    shutil.copytree(vds_run, log_dir)
    marker = str(tmp_path / "pwned")
    checkpoint = os.path.join(log_dir, "checkpoint")
    os.remove(os.path.join(checkpoint, RANDOM_STATE_FILE))
    with open(os.path.join(checkpoint, LEGACY_RANDOM_STATE_FILE), "wb") as file:
        pickle.dump({"numpy": _Payload(marker)}, file)
    _record_file(log_dir, RANDOM_STATE_FILE, LEGACY_RANDOM_STATE_FILE)
    with pytest.raises(SystemExit) as exit_info:
        train.main([*VDS, "--timesteps", "300", "--log-dir", log_dir, "--resume"])
    assert exit_info.value.code == 2
    err = capfd.readouterr().err
    assert "random_state.pkl (the checkpoint's random streams) holds more than data" in err
    assert "posix.mkdir is not a data type" in err and "Traceback" not in err
    assert not os.path.exists(marker)


def test_a_crafted_curriculum_state_does_not_run_code(vds_run: str, tmp_path: Any) -> None:
    path = str(tmp_path / "model.zip")
    marker = str(tmp_path / "pwned")
    with zipfile.ZipFile(os.path.join(vds_run, "final_model.zip")) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    state = th.load(io.BytesIO(entries["vds_curriculum.pt"]), weights_only=True)  # the real one is data only
    state["config"]["payload"] = _Payload(marker)
    crafted = io.BytesIO()
    th.save(state, crafted)
    entries["vds_curriculum.pt"] = crafted.getvalue()
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    with pytest.raises(ValueError, match=r"its VDS state vds_curriculum\.pt holds more than data .* could run code"):
        VDSCallback.load(path)
    assert not os.path.exists(marker)


def test_temporary_files_never_follow_a_planted_link(tmp_path: Any) -> None:
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me")
    outside_dir = tmp_path / "outside_dir"
    outside_dir.mkdir()
    (outside_dir / "file").write_text("keep me too")
    log_dir = tmp_path / "run"
    log_dir.mkdir()
    for name in ("run.json.tmp", "evaluations.csv.tmp", "progress.csv.tmp", "summary.json.tmp", "final_model.tmp.zip"):
        os.symlink(outside, log_dir / name)
    os.symlink(outside_dir, log_dir / "checkpoint.tmp")
    assert train.main([*UNIFORM, "--log-dir", str(log_dir)]) == 0
    assert outside.read_text() == "keep me" and sorted(os.listdir(outside_dir)) == ["file"]
    for name in ("run.json", "evaluations.csv", "summary.json", "final_model.zip", "checkpoint"):
        assert not os.path.islink(log_dir / name), name
    assert not any(os.path.lexists(log_dir / f"{name}.tmp") for name in ("run.json", "evaluations.csv", "checkpoint"))
    # The function itself: a link where its temporary file goes is replaced, never written through.
    os.symlink(outside, log_dir / "extra.json.tmp")
    atomic_write_json(str(log_dir / "extra.json"), {"a": 1})
    assert outside.read_text() == "keep me" and json.loads((log_dir / "extra.json").read_text()) == {"a": 1}


def test_a_run_directory_has_one_owner(tmp_path: Any) -> None:
    first = RunLock(str(tmp_path))
    first.acquire()
    with pytest.raises(ValueError, match=rf"is in use by process {os.getpid()} \(it holds run\.lock\): wait for it"):
        RunLock(str(tmp_path)).acquire()
    first.release()
    RunLock(str(tmp_path)).acquire()  # released: taken again


def test_a_platform_without_file_locks_warns_once_that_the_run_is_unlocked(tmp_path: Any, monkeypatch: Any) -> None:
    # Windows has no fcntl: RunLock takes no lock there, and says so instead of pretending.
    from sb3_vds.tools import run_dir

    monkeypatch.setitem(sys.modules, "fcntl", None)  # ``import fcntl`` raises ImportError
    monkeypatch.setattr(run_dir, "_WARNED_UNLOCKED", False)
    with pytest.warns(RuntimeWarning, match=r"cannot lock .* \(no fcntl\): nothing keeps a second process"):
        RunLock(str(tmp_path)).acquire()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        RunLock(str(tmp_path)).acquire()  # once per process
    assert RunLock(str(tmp_path)).try_acquire()


def test_a_second_process_is_refused_while_the_run_trains(tmp_path: Any) -> None:
    log_dir = str(tmp_path / "run")
    command = [sys.executable, "-m", "sb3_vds.train", *UNIFORM, "--timesteps", "1000", "--log-dir", log_dir]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    first = subprocess.Popen(command, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not os.path.exists(os.path.join(log_dir, "evaluations.csv")) and first.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.2)
    with paused(first):  # or, on a slow machine, the run could finish before the third one reaches the lock
        for extra in (["--resume"], ["--overwrite"], []):
            second = subprocess.run([*command, *extra], env=env, cwd=ROOT, capture_output=True, text=True)
            assert second.returncode == 2, (extra, second.stderr)
            assert second.stderr.strip().endswith(
                f"is in use by process {first.pid} (it holds run.lock): wait for it to "
                f"finish or stop it (kill -TERM {first.pid}), or pass another --log-dir."
            )
            assert len(second.stderr.strip().splitlines()) == 1
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err
    rows = [int(row["timesteps"]) for row in read_rows(os.path.join(log_dir, "evaluations.csv"))]
    assert rows == [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]


def test_resume_keeps_the_budget_and_trains_a_finished_run_only_when_asked(tmp_path: Any, capsys: Any) -> None:
    log_dir = str(tmp_path / "run")
    assert train.main([*UNIFORM, "--log-dir", log_dir]) == 0
    run_dir = RunDirectory(log_dir)
    summary, model_time = run_dir.read_summary(), os.path.getmtime(run_dir.file("final_model.zip"))
    # Left out, --timesteps is the run's own 200 (MazeA's default would train on to 20,000 steps): nothing to do.
    assert train.main(["--log-dir", log_dir, "--resume", "--verbose", "1"]) == 0
    assert "is finished at its budget, 200 steps: pass --timesteps to train it on" in capsys.readouterr().out
    assert run_dir.read_summary() == summary and os.path.getmtime(run_dir.file("final_model.zip")) == model_time
    assert run_dir.read_checkpoint_meta()["timesteps"] == 200
    # A larger budget trains it on; the summary then describes the longer run.
    assert train.main(["--log-dir", log_dir, "--resume", "--timesteps", "300", *TINY_CLI]) == 0
    assert run_dir.read_summary()["timesteps"] == 300 and run_dir.read_checkpoint_meta()["config"]["timesteps"] == 300


def test_overwrite_removes_only_the_runs_own_files(tmp_path: Any) -> None:
    log_dir = tmp_path / "run"
    assert train.main([*UNIFORM, "--log-dir", str(log_dir), "--heatmap-freq", "100"]) == 0
    assert any(name.endswith(".png") for name in os.listdir(log_dir / "heatmaps"))
    mine = ["heatmaps/mine.png", "events.out.tfevents.12345.othertool", "progress.csv.old", "notes.txt"]
    for name in mine:
        (log_dir / name).write_text("mine")
    ours = log_dir / "events.out.tfevents.1734567890.host.example.123.0"  # TensorBoard's own pattern
    ours.write_text("an old run's events")
    assert train.main([*UNIFORM, "--log-dir", str(log_dir), "--overwrite"]) == 0
    assert all((log_dir / name).read_text() == "mine" for name in mine)
    assert not ours.exists() and sorted(os.listdir(log_dir / "heatmaps")) == ["mine.png"]  # no --heatmap-freq now


class _VectorReward(gym.Wrapper):
    """A user env whose step returns its reward twice, as an array."""

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, np.array([reward, reward]), terminated, truncated, info


def test_a_reward_that_is_not_one_number_names_the_env() -> None:
    env = VecGoalCurriculum(DummyVecEnv([lambda: _VectorReward(gym.make("MazeA-v0"))]), n_candidates=4)
    env.reset()
    with pytest.raises(ValueError, match=r"MazeA-v0: step\(\) returned a reward that is not one number .* float\(reward\)"):
        env.step(np.zeros((1, 2), dtype=np.float32))


@pytest.mark.parametrize(
    "sent, code, aborted",
    [
        # A supervisor's requests (SIGUSR1), however many, and then one SIGTERM: a stop after the rollout.
        (["SIGUSR1", "SIGUSR1", "SIGUSR1", "SIGTERM"], 128 + signal.SIGUSR1, False),
        (["SIGTERM", "SIGUSR1", "SIGUSR1"], 128 + signal.SIGTERM, False),
        # A second SIGTERM aborts, a request between them or not.
        (["SIGTERM", "SIGUSR1", "SIGTERM"], 128 + signal.SIGTERM, True),
    ],
    ids=["requests-then-sigterm", "sigterm-then-requests", "sigterm-twice"],
)
def test_a_stop_request_never_aborts_a_run_and_a_second_sigterm_does(
    sent: list[str], code: int, aborted: bool, tmp_path: Any
) -> None:
    log_path = tmp_path / "log"
    with open(log_path, "wb") as log:
        process = subprocess.Popen([sys.executable, "-c", stopping_child(linger=3)], stderr=log)
    try:
        wait_for_line(str(log_path), b"ready")
        for name in sent:
            process.send_signal(getattr(signal, name))
            time.sleep(0.3)  # handled one by one (signals of one kind that wait together count once)
        assert process.wait(timeout=60) == code
    finally:
        process.kill()
    text = log_path.read_text()
    first = sent[0]
    assert text.count("stopping after the rollout in progress, with a checkpoint") == 1 and text.count(first) >= 1
    assert ("again: aborting now" in text) == aborted, text
