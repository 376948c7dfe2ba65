"""Fault injection: SIGKILL a real ``python -m sb3_vds.train`` run at chosen instants, resume it, check what survived.

Each trial starts a run (MazeA-v0, DDPG+HER+VDS with a tiny ensemble, 400 steps, an evaluation and a
checkpoint every 100) in a fresh directory and kills it with SIGKILL at one instant:

``fsync:<file>:<n>:half``
    at the ``n``-th time the process flushes ``<file>`` to disk (the basename of the file being written:
    ``model.zip``, ``replay_buffer.pkl``, ``chosen_goals.npy.tmp``, ``random_state.pkl.tmp``, ``meta.json.tmp``
    inside ``checkpoint.tmp/``; ``evaluations.csv.tmp``, ``progress.csv.tmp``, ``summary.json.tmp``,
    ``run.json.tmp``, ``final_model.tmp.zip``), with only the first half of its bytes written: a kill in the
    middle of that write;
``fsync:<file>:<n>:whole``
    the same, with the file whole and on disk but not yet renamed into place;
``rename:checkpoint.tmp:<n>``
    between the two renames that swap the ``n``-th checkpoint in (the previous one moved aside);
``time:<fraction>``
    from outside, at that fraction of the uninterrupted run's wall-clock after the process started (a late
    fraction may come after the run finished, under another load than the reference's: then the trial says
    ``killed=False`` and proves nothing).

Then ``--resume`` runs (with no injected fault) until the command succeeds, and the trial checks that the
evaluation rows are the uninterrupted run's set (every 100 steps, each exactly once), that the rows the
checkpoint covered are kept byte for byte, that ``progress.csv`` logs the uninterrupted run's steps (each
dump once), that ``summary.json`` covers the whole budget and that ``final_model.zip`` loads with its
curriculum. (The values after a resume are not bit-identical to the uninterrupted run's: the resumed process
resets its envs, which draws new episode starts.) ``make test`` runs a handful of instants
(``tests/test_fault_injection.py``); the full set::

    python -m benchmarks.fault_injection --output benchmarks/results/fault_injection.csv
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from sb3_vds.tools.arguments import CommandLineParser, positive_int

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMESTEPS = 400
EVAL_FREQ = 100
#: The run every trial kills: the tiny settings of the tests (small ensemble, 4 evaluation episodes).
TRAIN_ARGS = (
    *("--env", "MazeA-v0", "--curriculum", "vds", "--seed", "3", "--timesteps", str(TIMESTEPS)),
    *("--eval-freq", str(EVAL_FREQ), "--buffer-size", str(TIMESTEPS), "--eval-episodes", "4", "--eval-envs", "2"),
    *("--ensemble-hidden", "8", "--ensemble-batch", "16", "--n-candidates", "32"),
    *("--no-progress-bar", "--no-tensorboard", "--verbose", "0"),
)
#: Files rewritten by every checkpoint, and the run's other files, as the process flushes them.
CHECKPOINT_FILES = ("model.zip", "replay_buffer.pkl", "chosen_goals.npy.tmp", "random_state.pkl.tmp", "meta.json.tmp")
RUN_FILES = ("evaluations.csv.tmp", "progress.csv.tmp", "summary.json.tmp", "final_model.tmp.zip", "run.json.tmp")
#: The instants of ``make test``: inside each checkpoint file (the first checkpoint's meta.json included),
#: inside each CSV write, between the swap's renames, and one kill from outside.
QUICK_POINTS = (
    "fsync:meta.json.tmp:1:half",
    "fsync:model.zip:2:half",
    "fsync:replay_buffer.pkl:3:half",
    "fsync:chosen_goals.npy.tmp:2:half",
    "fsync:random_state.pkl.tmp:4:whole",
    "fsync:evaluations.csv.tmp:3:half",
    "fsync:progress.csv.tmp:1:half",
    "fsync:summary.json.tmp:1:half",
    "rename:checkpoint.tmp:2",
)


def all_points() -> list[str]:
    """The slower script's 60 instants: each file at several occurrences and in both phases, each swap, and kills
    from outside spread over the run."""
    checkpoints = [f"fsync:{name}:{n}:{phase}" for name in CHECKPOINT_FILES for n in (1, 2, 4) for phase in ("half", "whole")]
    evaluations = [f"fsync:evaluations.csv.tmp:{n}:{phase}" for n in (1, 3, 4) for phase in ("half", "whole")]
    progress = [f"fsync:progress.csv.tmp:{n}:{phase}" for n in (1, 3) for phase in ("half", "whole")]
    ends = [f"fsync:{name}:1:{phase}" for name in RUN_FILES[2:] for phase in ("half", "whole")]
    swaps = [f"rename:checkpoint.tmp:{n}" for n in (1, 2, 3, 4)]
    outside = [f"time:{fraction:.2f}" for fraction in (0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9)]
    return [*checkpoints, *evaluations, *progress, *ends, *swaps, *outside]


# The child: a training process that kills itself at the chosen instant ----------------------------------------


def _arm(point: str) -> None:
    """Make this process SIGKILL itself at ``point`` (an ``fsync:...`` or ``rename:...`` instant)."""
    kind, name, *rest = point.split(":")
    count = {"n": 0}
    target = int(rest[0])

    def reached(path: str) -> bool:
        if os.path.basename(path) != name:
            return False
        count["n"] += 1
        return count["n"] == target

    if kind == "fsync":
        phase = rest[1]
        real_fsync = os.fsync

        def fsync(fd: Any) -> None:
            fd = fd if isinstance(fd, int) else fd.fileno()
            path = os.readlink(f"/proc/self/fd/{fd}")
            if reached(path):
                if phase == "half":
                    os.truncate(path, os.path.getsize(path) // 2)  # by path: the descriptor may be read-only
                real_fsync(fd)
                os.kill(os.getpid(), signal.SIGKILL)
            real_fsync(fd)

        os.fsync = fsync
    elif kind == "rename":
        real_rename = os.rename

        def rename(src: Any, dst: Any, *args: Any, **kwargs: Any) -> None:
            if reached(os.fspath(src)):
                os.kill(os.getpid(), signal.SIGKILL)
            real_rename(src, dst, *args, **kwargs)

        os.rename = rename  # type: ignore[assignment]
    else:
        raise ValueError(f"unknown fault point {point!r}: fsync:FILE:N:half|whole, rename:checkpoint.tmp:N or time:SECONDS")


def _child(point: str, argv: Sequence[str]) -> int:
    from sb3_vds import train

    _arm(point)
    return train.main(argv)


# The parent: one trial --------------------------------------------------------------------------------------


@dataclass
class Trial:
    """One kill and its resumes.

    :param point: the instant
    :param killed: the process died of SIGKILL (False: it finished before reaching the instant)
    :param resumes: ``--resume`` commands until the run finished
    :param ok: every check passed
    :param problem: what failed, else ""
    :param seconds: the trial's wall-clock
    """

    point: str
    killed: bool
    resumes: int
    ok: bool
    problem: str
    seconds: float


def _command(log_dir: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sb3_vds.train", *TRAIN_ARGS, "--log-dir", log_dir, *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}


def _rows(path: str) -> list[dict[str, str]]:
    if not os.path.exists(path):
        return []
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


@dataclass
class Reference:
    """What the uninterrupted run wrote: its evaluation steps and the steps of its ``progress.csv`` rows."""

    eval_steps: list[int]
    progress_steps: list[str]
    seconds: float


def _progress_steps(log_dir: str) -> list[str]:
    return [row["time/total_timesteps"] for row in _rows(os.path.join(log_dir, "progress.csv"))]


def reference_run(work: str) -> Reference:
    """Train the same run uninterrupted, in ``work``."""
    log_dir = os.path.join(work, "reference")
    start = time.perf_counter()
    subprocess.run(_command(log_dir), check=True, env=_env(), cwd=ROOT, capture_output=True, text=True)
    steps = [int(row["timesteps"]) for row in _rows(os.path.join(log_dir, "evaluations.csv"))]
    return Reference(steps, _progress_steps(log_dir), time.perf_counter() - start)


def run_trial(point: str, work: str, reference: Reference) -> Trial:
    """Kill a run at ``point``, resume it until it finishes, and check it against ``reference``."""
    from sb3_vds.tools.run_dir import RunDirectory

    start = time.perf_counter()
    log_dir = os.path.join(work, point.replace(":", "_"))
    shutil.rmtree(log_dir, ignore_errors=True)
    if point.startswith("time:"):
        process = subprocess.Popen(_command(log_dir), env=_env(), cwd=ROOT, stderr=subprocess.DEVNULL)
        try:
            process.wait(timeout=float(point.split(":")[1]) * reference.seconds)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGKILL)
            process.wait()
        code = process.returncode
    else:
        child = [sys.executable, "-m", "benchmarks.fault_injection", "--child", point, "--", *_command(log_dir)[3:]]
        code = subprocess.run(child, env=_env(), cwd=ROOT, capture_output=True, text=True).returncode
    killed = code == -signal.SIGKILL
    before = _rows(os.path.join(log_dir, "evaluations.csv"))
    meta = RunDirectory(log_dir).read_checkpoint_meta() if killed else None
    covered = [row for row in before if meta is not None and int(row["timesteps"]) <= int(meta["timesteps"])]
    resumes, problem = 0, ""
    while killed and resumes < 3:
        resumes += 1
        status = subprocess.run(_command(log_dir, "--resume"), env=_env(), cwd=ROOT, capture_output=True, text=True)
        if status.returncode == 0:
            break
        problem = f"--resume exited {status.returncode}: {status.stderr.strip().splitlines()[-1:]}"
    else:
        if killed:
            problem = problem or "the run did not finish after 3 resumes"
    after = _rows(os.path.join(log_dir, "evaluations.csv"))
    steps = [int(row["timesteps"]) for row in after]
    if not problem and steps != reference.eval_steps:
        problem = f"evaluation rows at {steps}, not {reference.eval_steps}"
    if not problem and after[: len(covered)] != covered:
        problem = "rows the checkpoint covered changed"
    if not problem and _progress_steps(log_dir) != reference.progress_steps:
        problem = f"progress.csv logs steps {_progress_steps(log_dir)}, not {reference.progress_steps}"
    if not problem:
        problem = _check_outputs(log_dir)
    return Trial(point, killed, resumes, killed and not problem, problem, time.perf_counter() - start)


def _check_outputs(log_dir: str) -> str:
    """'' when the summary covers the budget and the final model loads with its curriculum, else what failed."""
    from stable_baselines3 import DDPG

    from sb3_vds import VDSCallback
    from sb3_vds.tools.experiment import make_train_env
    from sb3_vds.tools.run_dir import RunDirectory

    run_dir = RunDirectory(log_dir)
    if run_dir.read_summary()["timesteps"] != TIMESTEPS:
        return "summary.json's timesteps"
    path = run_dir.file("final_model.zip")
    env = make_train_env("MazeA-v0", 2, 0)
    model = DDPG.load(path, env=env)
    vds = VDSCallback.load(path, model=model)
    env.close()
    if model.num_timesteps != TIMESTEPS or vds.ensemble_size != 3:
        return "final_model.zip"
    return ""


def run_trials(points: Sequence[str], work: str, jobs: int = 1) -> list[Trial]:
    """Every trial of ``points`` in ``work``, ``jobs`` at a time, after the uninterrupted reference run."""
    reference = reference_run(work)
    with ThreadPoolExecutor(jobs) as pool:
        return list(pool.map(lambda point: run_trial(point, work, reference), points))


def write_results(trials: Sequence[Trial], path: str) -> None:
    """One CSV row per trial."""
    from sb3_vds.tools.run_dir import atomic_write

    def write(file: Any) -> None:
        writer = csv.writer(file, lineterminator="\n")
        writer.writerow(["point", "killed", "resumes", "ok", "problem", "seconds"])
        for trial in trials:
            writer.writerow([trial.point, trial.killed, trial.resumes, trial.ok, trial.problem, f"{trial.seconds:.1f}"])

    atomic_write(path, write)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.fault_injection``: every instant of :func:`all_points`, or ``--child`` (internal)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return _child(argv[1], argv[3:])
    parser = CommandLineParser(prog="python -m benchmarks.fault_injection", description=__doc__.split("\n")[0])
    parser.add_argument("--output", default=os.path.join(ROOT, "benchmarks", "results", "fault_injection.csv"))
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N instants")
    parser.add_argument("--jobs", type=positive_int, default=1, help="trials at a time")
    args = parser.parse_args(argv)
    points = all_points()[: args.limit]
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        reference = reference_run(work)
        trials: list[Trial] = []
        with ThreadPoolExecutor(args.jobs) as pool:
            for trial in pool.map(lambda point: run_trial(point, work, reference), points):
                trials.append(trial)
                print(
                    f"{trial.point}: killed={trial.killed} resumes={trial.resumes} ok={trial.ok} {trial.problem}", flush=True
                )
                write_results(trials, args.output)
    ok = sum(trial.ok for trial in trials)
    seconds = time.perf_counter() - start
    print(f"{ok}/{len(trials)} trials resumed to the uninterrupted run's set of rows in {seconds:.0f} s: {args.output}")
    return 0 if ok == len(trials) else 1


if __name__ == "__main__":
    sys.exit(main())
