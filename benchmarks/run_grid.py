"""Run a benchmark grid as separate processes, resumably; collect results into CSV.

    python -m benchmarks.run_grid --grid main-mazes            # two runs at a time on this machine
    python -m benchmarks.run_grid --grid all --jobs 2          # every grid of DEFAULT_ORDER
    python -m benchmarks.run_grid --grid hand-paper --ray-address auto   # one Ray task per run
    python -m benchmarks.run_grid --grid main-mazes --match 'MazeB-v0/*' --jobs 1   # a subset of a grid
    python -m benchmarks.run_grid --grid baseline-fetchpush --match '*/ddpg+her[[]sb3]/*'   # '[[]': a literal '['
    python -m benchmarks.run_grid --grid main-mazes --time-budget 90   # only the runs expected to end in 90 min
    python -m benchmarks.run_grid --grid main-fetchpush --stop-after 150   # end (resumably) in 150 min
    python -m benchmarks.run_grid --grid main-fetchpush --jobs 1 --torch-threads 2   # one run on both cores

Each run trains with ``python -m sb3_vds.train --resume`` in ``benchmarks/runs/<env>/<method>/s<seed>``
(checkpoints, TensorBoard; not committed). A finished run copies its ``evaluations.csv`` and
``summary.json`` to ``benchmarks/results/runs/...`` (committed); finished runs are never redone and an
interrupted one resumes from its last checkpoint. ``benchmarks/results/<grid>.csv`` holds one row per
evaluation: env, method, seed, timesteps, success_rate, success_rate_all, mean_return, wall_seconds.

SIGINT (Ctrl-C) or SIGTERM, to the runner or its process group, stops it: no run starts after it, each training
process stops with a checkpoint (``sb3_vds.train``; a second signal kills them), each run's line says the step it
resumes from, and the runner exits with 130 or 143 (:class:`RunnerSignals`).
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import functools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from types import FrameType
from typing import IO, Any

from packaging.version import Version

from benchmarks.cost import read_rows
from benchmarks.grids import DEFAULT_ORDER, GRIDS, Run
from sb3_vds.common.signals import HANDLED_SIGNALS, STOP_REQUEST_SIGNAL
from sb3_vds.tools.arguments import positive_int
from sb3_vds.tools.machine import cpu_model
from sb3_vds.tools.naming import her_twin, method_algo
from sb3_vds.tools.run_dir import (
    EVALUATIONS_FILE,
    SUMMARY_FILE,
    RunDirectory,
    RunLock,
    atomic_write,
    atomic_write_json,
)
from sb3_vds.tools.stopping import StopOnSignals, say

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def read_checkpoint(log_dir: str) -> dict[str, Any] | None:
    """The metadata of the newest complete checkpoint in ``log_dir``, or None."""
    return RunDirectory(log_dir).read_checkpoint_meta()


RUNS_DIR = os.path.join(HERE, "runs")
RESULTS_DIR = os.path.join(HERE, "results")
RESULT_FIELDS = ("env", "method", "seed", "timesteps", "success_rate", "success_rate_all", "mean_return", "wall_seconds")


#: Seconds a training process has to stop after a stop request (its rollout, then a checkpoint) before it is killed.
STOP_GRACE = 300.0


def request_stop(process: subprocess.Popen[bytes]) -> None:
    """Ask a training process to stop: SIGUSR1, on which ``sb3_vds.train`` stops with a checkpoint and never aborts,
    whatever other signals it received (:mod:`sb3_vds.tools.stopping`); SIGTERM where the OS has no SIGUSR1."""
    try:
        if STOP_REQUEST_SIGNAL is None:
            process.terminate()
        else:
            process.send_signal(STOP_REQUEST_SIGNAL)
    except ProcessLookupError:  # it ended meanwhile
        pass


class RunnerSignals(StopOnSignals):
    """SIGINT and SIGTERM for a runner on this machine. After the first, no run starts and every training process
    is asked to stop (:func:`request_stop`): ``sb3_vds.train`` then stops with a checkpoint, whether or not it also
    received the signal with the runner's process group (a terminal's Ctrl-C, ``kill -- -<group>``), and a checkout
    without that ends at once. A second signal kills them (each resumes from its last complete checkpoint). Each
    run's status line says where the next call resumes it.
    """

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.Lock()
        #: The live training processes.
        self._training: set[subprocess.Popen[bytes]] = set()

    def start(self, command: Sequence[str], log_path: str, **popen_kwargs: Any) -> subprocess.Popen[bytes] | None:
        """Start a training process that writes to ``log_path`` (opened for appending), or None after a signal."""
        with self._lock:
            if self.received is not None:
                return None
            with open(log_path, "ab") as log:
                process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, **popen_kwargs)
            self._training.add(process)
        if self.received is not None:  # a signal while it started, which the handler may not have seen it for
            request_stop(process)
        return process

    def finished(self, process: subprocess.Popen[bytes]) -> None:
        """Forget a process that has ended."""
        with self._lock:
            self._training.discard(process)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self.received is None:
            self.received = signum
            say(
                f"run_grid: {name}: no run starts after this; each training process stops with a checkpoint "
                "(a second signal kills them)."
            )
            for process in list(self._training):
                request_stop(process)
        else:
            say(f"run_grid: {name} again: killing the training processes; each resumes from its last complete checkpoint.")
            for process in list(self._training):
                try:
                    process.kill()
                except ProcessLookupError:  # it ended meanwhile
                    pass


def signal_status(run: Run, log_dir: str, returncode: int, received: int | None = None) -> str | None:
    """The status of a training process that a stop signal ended, else None: ``sb3_vds.train`` exits with 128 + the
    signal after its checkpoint, a process without handlers dies of it (``returncode < 0``).

    :param received: the signal the runner received, if any: the process ended of what the runner sent it then
        (a stop request, or SIGKILL after a second signal)
    """
    stop_signals = [*HANDLED_SIGNALS, *([signal.SIGKILL] if received is not None else [])]
    for signum in stop_signals:
        if returncode in (128 + signum, -signum):
            name = signal.Signals(received if received is not None else signum).name
            return f"stopped {run.key} by {name}: the next call resumes it from {resume_point(log_dir)}"
    return None


def resume_point(log_dir: str) -> str:
    """Where the next call resumes the run of ``log_dir``: its newest complete checkpoint, or the start."""
    checkpoint = read_checkpoint(log_dir)
    return f"its checkpoint at {checkpoint['timesteps']} steps" if checkpoint else "the start (no checkpoint yet)"


def result_dir(run: Run, results_dir: str = RESULTS_DIR) -> str:
    """Where a finished run's committed files live."""
    return os.path.join(results_dir, "runs", run.key)


def published_summary(run: Run, results_dir: str = RESULTS_DIR) -> dict[str, Any] | None:
    """The run's published ``summary.json``, or None where it has none yet."""
    path = os.path.join(result_dir(run, results_dir), SUMMARY_FILE)
    if not os.path.exists(path):
        return None
    with open(path) as file:
        return dict(json.load(file))


def is_finished(run: Run, results_dir: str = RESULTS_DIR) -> bool:
    """Whether the run reached its budget (its summary is in the results)."""
    summary = published_summary(run, results_dir)
    return summary is not None and int(summary["timesteps"]) >= run.timesteps


def read_evaluations(run: Run, results_dir: str = RESULTS_DIR) -> list[dict[str, float]]:
    """A finished run's evaluation rows up to its budget.

    Grids share runs by key, and a run trained further for a grid with a larger budget (FetchPush's 500k
    baseline continued to 1M for the main comparison) keeps one result directory: each grid reads its own
    budget's part of it. Training stops at the first whole rollout at or past a budget, with a final evaluation
    there: where the run was trained to stop at this budget (its command, or an earlier one), that evaluation is
    its last row even if it lies just past the budget (PointMaze's 1.2k-step rollouts end at 1,000,800).
    """
    directory = result_dir(run, results_dir)
    rows = RunDirectory(directory).read_evaluations()
    last: float = run.timesteps
    if run.timesteps in _trained_budgets(published_summary(run, results_dir) or {}):
        last = next((row["timesteps"] for row in rows if row["timesteps"] >= run.timesteps), run.timesteps)
    return [row for row in rows if row["timesteps"] <= last]


def _trained_budgets(summary: dict[str, Any]) -> set[int]:
    """The budgets a published run was trained to stop at: its command's ``--timesteps`` and its earlier commands'."""
    budgets = set()
    for entry in (summary, *summary.get("earlier_commands", [])):
        command = (entry.get("command") or "").split()
        if "--timesteps" in command:
            budgets.add(int(command[command.index("--timesteps") + 1]))
    return budgets


def run_command(run: Run, runs_dir: str = RUNS_DIR, torch_threads: int = 1) -> list[str]:
    """The exact command that trains ``run`` (recorded in its summary and in the report).

    :param torch_threads: torch's intra-op threads; only a run given the machine to itself should take
        more than one (two runs at a time on two cores each take one)
    """
    threads = [] if torch_threads == 1 else ["--torch-threads", str(torch_threads)]
    return [sys.executable, "-m", "sb3_vds.train", *run.train_args(os.path.join(runs_dir, run.key)), *threads]


LOCK_FILE = "runner.lock"
#: The runner's record, in a run's directory, of the code that trained it: one entry per training process it started
#: (the step it began at and the training checkout's commit), so that a published run names the one commit that
#: trained it whole (its summary's ``code_commit``), a grid pinned to a worktree included.
CODE_FILE = "code.json"


def checkout_commit(checkout: str) -> str | None:
    """The git commit of ``checkout``, with ``+modified`` where its ``sb3_vds/`` differs from it; None outside git."""
    try:
        head = subprocess.run(["git", "-C", checkout, "rev-parse", "HEAD"], capture_output=True, text=True, check=True)
        changed = subprocess.run(
            ["git", "-C", checkout, "status", "--porcelain", "--untracked-files=no", "--", "sb3_vds"],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("+modified" if changed.stdout.strip() else "")


def read_code_segments(log_dir: str) -> list[dict[str, Any]]:
    """The run's :data:`CODE_FILE` entries, oldest first ([] where the runner recorded none, or, with a warning, where
    the file is unreadable: the run then names no commit)."""
    path = os.path.join(log_dir, CODE_FILE)
    if not os.path.exists(path):
        return []
    try:
        with open(path) as file:
            segments = json.load(file)
        if not isinstance(segments, list) or not all(isinstance(entry, dict) for entry in segments):
            raise ValueError("not a list of entries")
        return segments
    except (OSError, ValueError) as error:
        warnings.warn(f"{path} is unreadable ({error}): the run's summary will name no commit.", stacklevel=2)
        return []


def record_code_segment(log_dir: str, from_timesteps: int, commit: str | None) -> None:
    """Add a training process's entry to the run's :data:`CODE_FILE` (rewritten whole, crash-safe)."""
    segments = [*read_code_segments(log_dir), {"from_timesteps": int(from_timesteps), "commit": commit}]
    atomic_write_json(os.path.join(log_dir, CODE_FILE), segments)


def code_commit(segments: Sequence[dict[str, Any]]) -> str | None:
    """The one commit that trained the steps a run kept, from step 0 on, or None: no record of its start (an older
    runner trained its first part), several commits, or a checkout outside git or with changes to ``sb3_vds/``.

    A process whose steps a later one trained again (it stopped before a checkpoint, and the next resumed from an
    earlier one) left nothing in the run: only the chain of entries each starting before the next one counts."""
    kept: list[dict[str, Any]] = []
    for entry in reversed(segments):
        if not kept or int(entry.get("from_timesteps", -1)) < int(kept[-1].get("from_timesteps", -1)):
            kept.append(entry)
    commits = {entry.get("commit") for entry in kept}
    if not kept or int(kept[-1].get("from_timesteps", -1)) != 0 or len(commits) != 1:
        return None
    (commit,) = commits
    return None if commit is None or commit.endswith("+modified") else str(commit)


def acquire_lock(log_dir: str) -> RunLock | None:
    """Claim a run directory for this runner: its held lock, or None if a live process holds it.

    Grids share runs, so two runners (say ``--grid main-mazes`` and ``--grid paper-ensemble-mazeb``) may
    reach the same run: the second skips it instead of training into the same checkpoint. The claim is an OS
    file lock (:class:`~sb3_vds.tools.run_dir.RunLock` on ``runner.lock``, beside the training process's own
    ``run.lock``): it goes with the process, so a killed runner leaves nothing to take over, and two runners
    that find it free at once cannot both get it.
    """
    lock = RunLock(log_dir, LOCK_FILE)
    return lock if lock.try_acquire() else None


def command_threads(summary: dict[str, Any]) -> int:
    """The torch threads a finished run trained with: its command's ``--torch-threads``, else one.

    Runs with one thread shared the 2 cores two at a time; a run with more held as many cores, so the report
    compares its wall-clock with no one-thread run's and counts a core per thread.
    """
    found = re.search(r"--torch-threads (\d+)", summary.get("command") or "")
    return int(found.group(1)) if found else 1


def kept_threads(log_dir: str, torch_threads: int) -> int:
    """The torch threads a run in ``log_dir`` trains with: a resumed run keeps its checkpoint's, else ``torch_threads``.

    Keeping them makes a run's wall-clock mean one thing (the report compares only one-thread runs'), and
    torch's sums do not change order mid-run.
    """
    checkpoint = read_checkpoint(log_dir)
    return torch_threads if checkpoint is None else int(checkpoint.get("config", {}).get("torch_threads", 1))


def in_series(version: str, series: str) -> bool:
    """Whether sb3_vds ``version`` trains as the runs of ``series`` do (``""``: the versions before 0.6)."""
    release = Version(version).release
    if not series:
        return release < (0, 6)
    return release[:2] == tuple(int(part) for part in series.split("."))


def measured_cost(run: Run, rows: Sequence[dict[str, str]]) -> dict[str, str] | None:
    """The newest ``benchmarks.cost`` row that stands for a VDS run's cost against its HER twin, or None.

    A row stands for the run where it measured the run's env, algorithm and ensemble preset with a version of the
    run's series and the grids' DummyVecEnv, and the run is in the default configuration (the one
    ``benchmarks.cost`` trains) and changes no ensemble setting beyond the preset.

    :param run: the run
    :param rows: ``cost.csv``'s rows, oldest first
    :return: the row
    """
    if run.curriculum != "vds" or run.config != "default" or run.ensemble:
        return None
    measured = [
        row
        for row in rows
        if (row.get("curriculum") or "vds") == "vds" and row["env"] == run.env and row["algo"] == run.algo
        and row["vec_env"] == "dummy"
        and row["ensemble_preset"] == run.ensemble_preset and "--vds-args" not in row.get("command", "")
        and row.get("sb3_vds") and in_series(row["sb3_vds"], run.series)
    ]  # fmt: skip
    return measured[-1] if measured else None


def estimated_seconds(
    run: Run,
    runs_dir: str = RUNS_DIR,
    results_dir: str = RESULTS_DIR,
    torch_threads: int = 1,
    spare_core: bool = False,
) -> float | None:
    """Wall-clock seconds ``run`` still needs, estimated from the finished runs in ``results_dir``.

    Seconds per step (training plus evaluation, from each ``summary.json``) are the median over the finished
    runs of the same env and method. A method with none borrows its HER twin's pace times the ratio
    ``benchmarks.cost`` measured between them (``cost.csv`` in ``results_dir``, :func:`measured_cost`), where
    both are there: an ensemble can cost several times HER's wall-clock. Else it borrows the pace of the same env
    and algorithm. Another algorithm's runs do not estimate it: SAC's batch of 1000 and one env make its steps
    several times DDPG's. The steps left discount what the checkpoint a resume in ``runs_dir`` starts from has
    done. Runs that shared the machine alike estimate best.

    ``benchmarks.cost`` trains the ensemble in the training loop. A run whose ensemble worker gets a core of its own
    (``--background-updates auto`` on one torch thread) trains it beside the policy instead, so its wall-clock is the
    longer of the two parts: HER's pace times the larger of 1 and the ensemble's share, ``ratio - 1`` (series 0.6's
    authors-maze ensemble on FetchPush: ratio 1.569, and 11.6 s per 1k steps against HER's 11.3).

    :param torch_threads: the run's torch threads: runs trained with as many estimate it, where there are any
    :param spare_core: whether the machine has a core that the runs beside this one leave free for its ensemble
        worker
    :return: the estimate, or None when no run of this env and algorithm has finished
    """
    env_dir = os.path.dirname(os.path.dirname(result_dir(run, results_dir)))
    alike: dict[str, list[float]] = {}
    every: dict[str, list[float]] = {}
    for method in sorted(os.listdir(env_dir)) if os.path.isdir(env_dir) else []:
        for seed_dir in sorted(os.listdir(os.path.join(env_dir, method))):
            path = os.path.join(env_dir, method, seed_dir, SUMMARY_FILE)
            if os.path.exists(path):
                with open(path) as file:
                    summary = json.load(file)
                rate = (summary["wall_seconds"] + summary.get("eval_seconds", 0.0)) / summary["timesteps"]
                every.setdefault(method, []).append(rate)
                if command_threads(summary) == torch_threads:
                    alike.setdefault(method, []).append(rate)
    cost = measured_cost(run, read_rows(os.path.join(results_dir, "cost.csv")))
    twin = her_twin(run.method)
    rates: list[float] = []
    scale = 1.0
    for per_step in (alike, every):
        same_algo = [rate for method, rates in per_step.items() if method_algo(method) == run.algo for rate in rates]
        if per_step.get(run.method):
            rates = per_step[run.method]
        elif cost is not None and twin is not None and per_step.get(twin):
            ratio = float(cost["ratio"])
            rates, scale = per_step[twin], max(1.0, ratio - 1.0) if spare_core and torch_threads == 1 else ratio
        else:
            rates = same_algo
        if rates:
            break
    if not rates:
        return None
    checkpoint = read_checkpoint(os.path.join(runs_dir, run.key))
    steps_left = max(0, run.timesteps - (checkpoint["timesteps"] if checkpoint is not None else 0))
    return float(sorted(rates)[len(rates) // 2]) * scale * steps_left


def execute(
    run: Run,
    runs_dir: str = RUNS_DIR,
    results_dir: str = RESULTS_DIR,
    deadline: float | None = None,
    stop_at: float | None = None,
    torch_threads: int = 1,
    checkout: str = ROOT,
    spare_core: bool = False,
    signals: RunnerSignals | None = None,
) -> str:
    """Train one run to its budget (resuming if it was interrupted) and publish its results.

    :param deadline: a ``time.time()`` by which the run must be expected to finish, else it is not started
        (see :func:`estimated_seconds`; a run with no estimate is not started either)
    :param stop_at: a ``time.time()`` at which the training process is asked to stop (:func:`request_stop`:
        ``sb3_vds.train`` stops with a checkpoint) and the next call resumes it; after it, the run is not started
    :param torch_threads: torch's threads in the training process (see :func:`run_command`); a run resumed
        from a checkpoint keeps the threads it was trained with (:func:`kept_threads`)
    :param checkout: the sb3_vds checkout whose ``sb3_vds.train`` trains it (default this one): a grid keeps the
        code version it started with (a worktree pinned at its commit) while this runner estimates and publishes
    :param spare_core: whether the runs beside this one leave a core free for its ensemble worker (the estimate,
        :func:`estimated_seconds`)
    :param signals: the runner's SIGINT and SIGTERM (:class:`RunnerSignals`): after one, the run is not started
    :return: a one-line status
    """
    if is_finished(run, results_dir):
        return f"done already: {run.key}"
    if stop_at is not None and time.time() >= stop_at:
        return f"not started {run.key}: past --stop-after"
    if signals is not None and signals.received is not None:
        return f"not started {run.key}: the runner received {signal.Signals(signals.received).name}"
    log_dir = os.path.join(runs_dir, run.key)
    refused = _unresumable_continuation(run, log_dir, results_dir)
    if refused:
        return refused
    torch_threads = kept_threads(log_dir, torch_threads)
    if deadline is not None:
        needed = estimated_seconds(run, runs_dir, results_dir, torch_threads, spare_core)
        left = deadline - time.time()
        if needed is None:
            return (
                f"not started {run.key}: no finished {run.env} {run.algo} run to estimate its duration from "
                "(--stop-after needs no estimate)"
            )
        if needed > left:
            return f"not started {run.key}: needs about {needed / 60:.0f} min, {max(0.0, left) / 60:.0f} min left"
    os.makedirs(log_dir, exist_ok=True)
    lock = acquire_lock(log_dir)
    if lock is None:
        return f"skipped {run.key}: another runner is training it"
    try:
        if is_finished(run, results_dir):  # finished by that other runner while this one waited
            return f"done already: {run.key}"
        return _train_and_publish(run, log_dir, runs_dir, results_dir, stop_at, torch_threads, checkout, signals)
    finally:
        lock.release()


def _unresumable_continuation(run: Run, log_dir: str, results_dir: str) -> str | None:
    """Why a published run cannot be continued to ``run``'s larger budget, or None.

    A run published at a smaller budget continues from the checkpoint its training left at the end. Without that
    checkpoint (a new checkout holds no ``benchmarks/runs``), ``--resume`` would start again from step 0, or from
    an older checkpoint, and its files would replace the published run's, which other grids read.
    """
    summary = published_summary(run, results_dir)
    if summary is None:
        return None
    published = int(summary["timesteps"])
    checkpoint = read_checkpoint(log_dir) if os.path.isdir(log_dir) else None
    at = 0 if checkpoint is None else int(checkpoint["timesteps"])
    if at >= published:
        return None
    return (
        f"not started {run.key}: it is published at {published} steps, and {log_dir} holds "
        f"{'no checkpoint' if checkpoint is None else f'a checkpoint at {at} steps'}: continuing would train it again "
        f"from step {at} and replace the published run. Restore its checkpoint, or retrain it under another series."
    )


def _train_and_publish(
    run: Run,
    log_dir: str,
    runs_dir: str,
    results_dir: str,
    stop_at: float | None = None,
    torch_threads: int = 1,
    checkout: str = ROOT,
    signals: RunnerSignals | None = None,
) -> str:
    command = run_command(run, runs_dir, torch_threads)
    threads = str(torch_threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "PYTHONPATH": checkout}
    start = time.time()
    # What an earlier command published (a run continued to a larger budget); the lock keeps it as it is meanwhile.
    before = published_summary(run, results_dir)
    # Trained here from step 0 to the end, or from the published budget on (a continuation): the runner knows the
    # CPU this part ran on (see the summary below).
    start_checkpoint = read_checkpoint(log_dir)
    whole_here = start_checkpoint is None and before is None
    continued_on_this_cpu = (
        before is not None
        and start_checkpoint is not None
        and int(start_checkpoint["timesteps"]) == int(before["timesteps"])
        and before.get("cpu") == cpu_model()
    )
    from_timesteps = 0 if start_checkpoint is None else int(start_checkpoint["timesteps"])
    record_code_segment(log_dir, from_timesteps, checkout_commit(checkout))
    starter = signals if signals is not None else RunnerSignals()  # without a runner's signals: only its start()
    process = starter.start(command, os.path.join(log_dir, "train.log"), cwd=checkout, env=env)
    if process is None:
        assert starter.received is not None
        return f"not started {run.key}: the runner received {signal.Signals(starter.received).name}"
    try:
        returncode = process.wait(timeout=None if stop_at is None else max(0.0, stop_at - time.time()))
    except subprocess.TimeoutExpired:
        # sb3_vds.train stops with a checkpoint; a checkout without that dies of the request, which is safe even
        # mid-checkpoint: the next --resume recovers the swap (RunDirectory.recover_checkpoint).
        request_stop(process)
        try:
            process.wait(timeout=STOP_GRACE)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        return f"stopped {run.key} at --stop-after: the next call resumes it from {resume_point(log_dir)}"
    finally:
        starter.finished(process)
    if returncode != 0:
        stopped = signal_status(run, log_dir, returncode, starter.received)
        return stopped if stopped is not None else f"FAILED ({returncode}) {run.key}: see {log_dir}/train.log"
    target = result_dir(run, results_dir)
    os.makedirs(target, exist_ok=True)
    # Crash-safe, the summary (a finished run's mark) last: a kill leaves the old files or the new ones.
    with open(os.path.join(log_dir, EVALUATIONS_FILE), "rb") as source:
        evaluations = source.read()
    atomic_write(os.path.join(target, EVALUATIONS_FILE), lambda file: file.write(evaluations), binary=True)
    with open(os.path.join(log_dir, SUMMARY_FILE)) as file:
        summary = json.load(file)
    summary["method"] = run.method  # the grid's label, variant included
    summary["command"] = " ".join(["python", *command[1:]]).replace(ROOT + os.sep, "")
    if whole_here or continued_on_this_cpu:
        # A checkout from before summaries recorded the CPU (series 0.6's pinned one) leaves it out; wall-clock
        # ratios compare only twins trained on one CPU model. A resumed run may have begun elsewhere; a continued
        # one keeps its first part's CPU where this part ran on the same model, and records none where not.
        summary.setdefault("cpu", cpu_model())
    commit = code_commit(read_code_segments(log_dir))
    if commit is not None:
        summary["code_commit"] = commit
    if before is not None:
        # A run continued to a larger budget: its first part came from the earlier command(s).
        earlier = before.get("earlier_commands", [])
        if before.get("command") != summary["command"]:
            earlier = [*earlier, {"timesteps": before["timesteps"], "command": before.get("command")}]
        if earlier:
            summary["earlier_commands"] = earlier
    atomic_write_json(os.path.join(target, SUMMARY_FILE), summary)
    return f"finished {run.key} in {time.time() - start:.0f}s"


def collect(grid: str, runs: Iterable[Run], results_dir: str = RESULTS_DIR) -> str:
    """Write ``<grid>.csv`` from the finished runs' evaluations (in one atomic rename); return its path."""
    path = os.path.join(results_dir, f"{grid}.csv")
    os.makedirs(results_dir, exist_ok=True)
    rows = [
        {"env": run.env, "method": run.method, "seed": run.seed, **row}
        for run in runs
        if is_finished(run, results_dir)
        for row in read_evaluations(run, results_dir)
    ]

    def write(file: IO[str]) -> None:
        writer = csv.DictWriter(file, fieldnames=RESULT_FIELDS)
        writer.writeheader()
        writer.writerows(rows)

    atomic_write(path, write)
    return path


def run_local(runs: Sequence[Run], jobs: int, executor: Callable[[Run], str] = execute) -> list[str]:
    """Run ``runs`` ``jobs`` at a time in this machine's processes."""
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        statuses = []
        for status in pool.map(executor, runs):
            print(status, flush=True)
            statuses.append(status)
    return statuses


#: A finished run's files, which a Ray task sends back to the driver.
RESULT_FILES = (EVALUATIONS_FILE, SUMMARY_FILE)
#: What a Ray cluster's workers do not need of this checkout (the rest is uploaded as their working dir).
RAY_EXCLUDES = [".git", ".venv", "runs", "benchmarks/runs", "benchmarks/results", "benchmarks/plots"]


def _execute_and_read(run: Run, executor: Callable[[Run], str], results_dir: str | None) -> tuple[str, dict[str, str]]:
    """Ray task: train ``run`` with ``executor`` on the worker, return its status and its result files."""
    status = executor(run)
    directory = result_dir(run, results_dir if results_dir is not None else RESULTS_DIR)
    files = {}
    for name in RESULT_FILES:
        path = os.path.join(directory, name)
        if os.path.exists(path):
            with open(path) as file:
                files[name] = file.read()
    return status, files


def run_ray(
    runs: Sequence[Run],
    address: str,
    jobs: int = 2,
    executor: Callable[[Run], str] = execute,
    results_dir: str = RESULTS_DIR,
    worker_results_dir: str | None = None,
) -> list[str]:
    """Run every run as a Ray task (one CPU each); the finished runs' files come back to ``results_dir``.

    ``address="local"`` starts a Ray instance on this machine with ``jobs`` CPUs (Ray >= 2.50 dropped
    ``local_mode``); anything else (``"auto"``, ``"ray://host:10001"``) joins that cluster, uploading this
    checkout (less :data:`RAY_EXCLUDES`) as the workers' working directory; the workers' Python needs
    sb3_vds's requirements (``pip install -e .[extra,benchmarks] -c constraints.txt`` on every node). Each
    task trains on its worker's disk and sends the result files back, so nodes need no shared storage; a
    task Ray retries on another node starts that run over. Ray runs its workers (and so the training
    processes) at nice 15: on a machine shared with other work they yield.

    :param runs: the runs to train
    :param address: ``"local"`` or a Ray cluster address
    :param jobs: CPUs of the local instance (ignored for a cluster)
    :param executor: trains one run and returns its status line
    :param results_dir: where the driver writes the finished runs' files
    :param worker_results_dir: where ``executor`` leaves them on the worker (default: the worker's
        ``benchmarks/results``)
    """
    import ray

    # A Ray worker holds neither the published files nor the checkpoints: a run published at a smaller budget
    # would start again from step 0 there and replace the published run. The local runner continues it.
    refused = {
        run.key: f"not started {run.key}: it is published at a smaller budget, and a Ray worker has no checkpoint "
        "to continue it from: run it with the local runner (--jobs)"
        for run in runs
        if published_summary(run, results_dir) is not None and not is_finished(run, results_dir)
    }
    for status in refused.values():
        print(status, flush=True)
    runs = [run for run in runs if run.key not in refused]
    if address == "local":
        ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, runtime_env={"working_dir": ROOT, "excludes": RAY_EXCLUDES})
    try:
        remote = ray.remote(num_cpus=1)(_execute_and_read)
        outputs = ray.get([remote.remote(run, executor, worker_results_dir) for run in runs])
    finally:
        ray.shutdown()
    statuses = list(refused.values())
    for run, (status, files) in zip(runs, outputs, strict=True):
        if files:
            target = result_dir(run, results_dir)
            os.makedirs(target, exist_ok=True)
            # The summary (a finished run's mark) last, each file crash-safe.
            for name in sorted(files, key=lambda name: name == SUMMARY_FILE):
                atomic_write(os.path.join(target, name), functools.partial(_write_text, text=files[name]))
        print(status, flush=True)
        statuses.append(status)
    return statuses


def _write_text(file: Any, text: str) -> None:
    file.write(text)


def unique_runs(grids: Sequence[str]) -> list[Run]:
    """The runs of ``grids`` in order, each key once (grids share their default runs)."""
    seen: set[str] = set()
    runs = []
    for grid in grids:
        for run in GRIDS[grid]:
            if run.key not in seen:
                seen.add(run.key)
                runs.append(run)
    return runs


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description="Run sb3_vds benchmark grids (resumable).")
    parser.add_argument("--grid", nargs="+", default=["all"], help=f"grids ({', '.join(GRIDS)}) or 'all'")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time on this machine")
    parser.add_argument("--ray-address", default=None, help="run on Ray: 'auto', a cluster address, or 'local'")
    parser.add_argument("--collect-only", action="store_true", help="only rebuild the result CSVs")
    parser.add_argument("--list", action="store_true", help="print the runs and their state")
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="MINUTES",
        help="start only the runs expected to finish within MINUTES of now, estimated from the finished "
        "runs of the same env (for a time-limited machine: an interrupted run only resumes on the same disk)",
    )
    parser.add_argument(
        "--stop-after",
        type=float,
        default=None,
        metavar="MINUTES",
        help="ask the training processes to stop MINUTES from now (sb3_vds.train finishes its rollout and "
        "writes a checkpoint), and start no run after that (for a time-limited machine: each resumes from its "
        "checkpoint on the next call, on the same disk)",
    )
    parser.add_argument(
        "--torch-threads",
        type=positive_int,
        default=1,
        metavar="N",
        help="torch threads per training process (default 1; give one run the whole machine with --jobs 1 "
        "--torch-threads 2, e.g. a run that does not fit a time-limited session at one thread)",
    )
    parser.add_argument(
        "--train-checkout",
        default=ROOT,
        metavar="DIR",
        help="train with the sb3_vds of this checkout (a worktree pinned at the commit a grid started with), while "
        "this runner estimates, publishes and collects (default: this checkout)",
    )
    parser.add_argument("--match", default="*", help="only the runs whose key (<env>/<method>/s<seed>) matches this glob")
    args = parser.parse_args(argv)
    if not os.path.isfile(os.path.join(args.train_checkout, "sb3_vds", "train.py")):
        parser.error(f"--train-checkout {args.train_checkout}: no sb3_vds/train.py there; give an sb3_vds checkout")
    cores = os.cpu_count() or 1
    if args.torch_threads > 1 and not args.ray_address and args.jobs * args.torch_threads > cores:
        parser.error(
            f"--jobs {args.jobs} x --torch-threads {args.torch_threads} asks for more than this machine's {cores} cores: "
            "lower one of them (the report counts a core per thread)"
        )
    grids = list(DEFAULT_ORDER) if args.grid == ["all"] else args.grid
    unknown = [grid for grid in grids if grid not in GRIDS]
    if unknown:
        parser.error(f"unknown grids {unknown}; choose from {list(GRIDS)}")
    runs = [run for run in unique_runs(grids) if fnmatch.fnmatchcase(run.key, args.match)]
    if not runs:
        hint = " (brackets are glob character classes: write '[[]' for a literal '[')" if "[" in args.match else ""
        parser.error(f"no run of {grids} matches --match {args.match!r}{hint}; see --list for the keys")
    if args.list:
        for run in runs:
            print(("done " if is_finished(run) else "todo ") + run.key)
        return 0
    signals = None
    if not args.collect_only:
        todo = [run for run in runs if not is_finished(run)]
        if args.ray_address:
            if args.time_budget is not None or args.stop_after is not None or args.torch_threads != 1:
                parser.error("--time-budget, --stop-after and --torch-threads are for this machine's runs, not for Ray")
            run_ray(todo, args.ray_address, args.jobs)
        else:
            now = time.time()
            deadline = None if args.time_budget is None else now + 60 * args.time_budget
            stop_at = None if args.stop_after is None else now + 60 * args.stop_after
            with RunnerSignals() as signals:
                executor = functools.partial(
                    execute,
                    deadline=deadline,
                    stop_at=stop_at,
                    torch_threads=args.torch_threads,
                    checkout=os.path.abspath(args.train_checkout),
                    spare_core=args.jobs * args.torch_threads < cores,
                    signals=signals,
                )
                run_local(todo, args.jobs, executor)
    for grid in grids:
        print("wrote", collect(grid, GRIDS[grid]))
    # Stopped by a signal: each run's line above says where the next call resumes it.
    return 0 if signals is None or signals.received is None else 128 + signals.received


if __name__ == "__main__":
    sys.exit(main())
