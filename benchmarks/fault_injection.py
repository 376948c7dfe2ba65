"""Fault injection: SIGKILL a real ``python -m sb3_vds.train`` run at chosen instants, resume it, check what survived.

Each trial starts a run (MazeA-v0, DDPG+HER+VDS with a tiny ensemble, 400 steps, an evaluation and a
checkpoint every 100) in a fresh directory and kills it with SIGKILL at one instant:

``fsync:<file>:<n>:half``
    at the ``n``-th time the process flushes ``<file>`` to disk (the basename of the file being written:
    ``model.zip``, ``model.zip.tmp`` (the zip rewritten with the curriculum's state), ``replay_buffer.pkl``,
    ``chosen_goals.npy.tmp``, ``random_state.json.tmp``, ``meta.json.tmp`` inside ``checkpoint.tmp/``;
    ``evaluations.csv.tmp``, ``progress.csv.tmp``, ``summary.json.tmp``, ``run.json.tmp``,
    ``final_model.tmp.zip`` and its ``.tmp``), with only the first half of its bytes written: a kill in the
    middle of that write;
``fsync:<file>:<n>:whole``
    the same, with the file whole and on disk but not yet renamed into place;
``rename:checkpoint.tmp:<n>``
    between the two renames that swap the ``n``-th checkpoint in (the previous one moved aside);
``time:<fraction>``
    from outside, at that fraction of the uninterrupted run's wall-clock after the process started (the fastest
    of :data:`TIMED_REFERENCES` uninterrupted runs: one slowed by a passing load would put late fractions after
    the trials' end; a late fraction may still come after the run finished, under another load than the
    reference's: then the trial says ``killed=False`` and proves nothing);
``sigint:<instant>``, ``sigterm:<instant>``
    SIGINT or SIGTERM instead of SIGKILL, at one of the instants above or ``eval:<n>`` (when the ``n``-th
    evaluation starts); the run must stop by itself with 130 or 143 after writing a checkpoint
    (``sigint2:<instant>``: two SIGINTs, the second aborting at once). A signal from outside may also come
    while Python still imports the CLI, before its handlers exist: the process then dies of it, which is fine
    only if it had written no results yet;
``oserror:<errno name>:<file>:<n>``
    the ``n``-th flush of ``<file>`` fails as a full disk (``ENOSPC``) or a read-only directory (``EROFS``)
    makes it fail, half of it written: the run must exit 1 with one line and leave no partial checkpoint;
``concurrent:<n>``
    a ``--resume`` of the same directory started once the run has written its ``n``-th evaluation row: it must
    be refused (the run's lock) while the run finishes untouched.

Then ``--resume`` runs (with no injected fault) until the command succeeds, and the trial checks that the
evaluation rows are the uninterrupted run's set (every 100 steps, each exactly once), that the rows the
checkpoint covered are kept byte for byte, that ``progress.csv`` logs the uninterrupted run's steps (each
dump once), that ``summary.json`` covers the whole budget and that ``final_model.zip`` loads with its
curriculum. (The values after a resume are not bit-identical to the uninterrupted run's: the resumed process
resets its envs, which draws new episode starts.) A signal's trial also checks the run's last line (how to
resume, at the step of the checkpoint it wrote) and that no traceback was printed; a failed write's, the one
line and that no ``checkpoint.tmp/`` is left. ``make test`` runs a handful of instants of each set
(``tests/test_fault_injection.py``); the full sets::

    python -m benchmarks.fault_injection --points kill --jobs 2      # benchmarks/results/fault_injection.csv
    python -m benchmarks.fault_injection --points signals --jobs 2   # benchmarks/results/fault_injection_signals.csv
"""

from __future__ import annotations

import contextlib
import csv
import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from sb3_vds.tools.arguments import CommandLineParser, positive_int

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMESTEPS = 400
EVAL_FREQ = 100
#: The run every trial kills: the tiny settings of the tests (small policy and ensemble, 4 evaluation episodes).
TRAIN_ARGS = (
    *("--env", "MazeA-v0", "--curriculum", "vds", "--seed", "3", "--timesteps", str(TIMESTEPS)),
    *("--eval-freq", str(EVAL_FREQ), "--buffer-size", str(TIMESTEPS), "--eval-episodes", "4", "--eval-envs", "2"),
    *("--net-arch", "16", "--ensemble-hidden-sizes", "8", "--ensemble-batch-size", "16", "--n-candidates", "32"),
    *("--no-progress-bar", "--no-tensorboard", "--verbose", "0"),
)
#: Files rewritten by every checkpoint, and the run's other files, as the process flushes them.
#: ``model.zip.tmp`` is the model's zip rewritten with the curriculum's state in it, renamed over ``model.zip``;
#: ``final_model.tmp.zip.tmp`` the same for the final model.
CHECKPOINT_FILES = (
    "model.zip",
    "model.zip.tmp",
    "replay_buffer.pkl",
    "chosen_goals.npy.tmp",
    "random_state.json.tmp",
    "meta.json.tmp",
)
RUN_FILES = (
    "evaluations.csv.tmp",
    "progress.csv.tmp",
    "summary.json.tmp",
    "final_model.tmp.zip",
    "final_model.tmp.zip.tmp",
    "run.json.tmp",
)
#: The instants of ``make test``: inside each checkpoint file (the first checkpoint's meta.json included),
#: inside each CSV write, between the swap's renames, and one kill from outside.
QUICK_POINTS = (
    "fsync:meta.json.tmp:1:half",
    "fsync:model.zip:2:half",
    "fsync:model.zip.tmp:3:half",
    "fsync:replay_buffer.pkl:3:half",
    "fsync:chosen_goals.npy.tmp:2:half",
    "fsync:random_state.json.tmp:4:whole",
    "fsync:evaluations.csv.tmp:3:half",
    "fsync:progress.csv.tmp:1:half",
    "fsync:summary.json.tmp:1:half",
    "rename:checkpoint.tmp:2",
)


def all_points() -> list[str]:
    """The slower script's 68 instants: each file at several occurrences and in both phases, each swap, and kills
    from outside spread over the run."""
    checkpoints = [f"fsync:{name}:{n}:{phase}" for name in CHECKPOINT_FILES for n in (1, 2, 4) for phase in ("half", "whole")]
    evaluations = [f"fsync:evaluations.csv.tmp:{n}:{phase}" for n in (1, 3, 4) for phase in ("half", "whole")]
    progress = [f"fsync:progress.csv.tmp:{n}:{phase}" for n in (1, 3) for phase in ("half", "whole")]
    ends = [f"fsync:{name}:1:{phase}" for name in RUN_FILES[2:] for phase in ("half", "whole")]
    swaps = [f"rename:checkpoint.tmp:{n}" for n in (1, 2, 3, 4)]
    outside = [f"time:{fraction:.2f}" for fraction in (0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9)]
    return [*checkpoints, *evaluations, *progress, *ends, *swaps, *outside]


#: Signals inside an evaluation, inside checkpoint writes (the first one's metadata included), inside a CSV write,
#: between a swap's renames and from outside; second SIGINTs; full disks and a read-only directory at checkpoint
#: files and at a CSV; a concurrent ``--resume``.
SIGNAL_POINTS = (
    "sigterm:eval:2",
    "sigint:eval:3",
    "sigint:fsync:meta.json.tmp:1:whole",
    "sigterm:fsync:model.zip:2:whole",
    "sigint:fsync:replay_buffer.pkl:3:whole",
    "sigterm:fsync:evaluations.csv.tmp:2:whole",
    "sigterm:rename:checkpoint.tmp:2",
    "sigterm:time:0.50",
    "sigint:time:0.70",
    "sigint2:eval:2",
    "sigint2:fsync:model.zip:2:whole",
    "oserror:ENOSPC:replay_buffer.pkl:1",
    "oserror:ENOSPC:model.zip:3",
    "oserror:ENOSPC:model.zip.tmp:2",
    "oserror:EROFS:meta.json.tmp:2",
    "oserror:ENOSPC:evaluations.csv.tmp:2",
    "concurrent:2",
)
#: The sets of instants ``--points`` names, and the file each writes.
POINT_SETS = {
    "kill": (all_points, "fault_injection.csv"),
    "signals": (lambda: list(SIGNAL_POINTS), "fault_injection_signals.csv"),
}


# The child: a training process that kills itself at the chosen instant ----------------------------------------


#: Exit status of a run stopped by each signal kind, and of one whose write failed.
SIGNAL_KINDS = {"sigint": (signal.SIGINT, 1, 130), "sigint2": (signal.SIGINT, 2, 130), "sigterm": (signal.SIGTERM, 1, 143)}
WRITE_FAILED_CODE = 1


def _arm(point: str) -> None:
    """Make this process SIGKILL itself at ``point`` (an ``fsync:...`` or ``rename:...`` instant), send itself
    a signal there (``sigint:...``, ``sigterm:...``) or fail that write (``oserror:...``)."""
    head, _, instant = point.partition(":")
    if head in SIGNAL_KINDS:
        signum, times, _ = SIGNAL_KINDS[head]

        def send() -> None:
            for _ in range(times):
                os.kill(os.getpid(), signum)

        _arm_instant(instant, send)
    elif head == "oserror":
        code, _, instant = instant.partition(":")
        _arm_instant(f"fsync:{instant}:half", lambda: None, error=getattr(errno, code))
    else:
        _arm_instant(point, lambda: os.kill(os.getpid(), signal.SIGKILL))


def _arm_instant(point: str, act: Any, error: int | None = None) -> None:
    """Run ``act()`` at ``point``: inside the ``n``-th flush of a file (``fsync:<file>:<n>[:half|whole]``: after
    truncating it to half its bytes with ``half``), before the ``n``-th swap of a checkpoint
    (``rename:checkpoint.tmp:<n>``), or when the ``n``-th evaluation starts (``eval:<n>``); with ``error``,
    that flush then fails with that errno."""
    kind, name, *rest = point.split(":")
    count = {"n": 0}
    if kind == "eval":
        from sb3_vds.tools import eval_checkpoint

        real_evaluate = eval_checkpoint.evaluate_success
        target = int(name)

        def evaluate(*args: Any, **kwargs: Any) -> Any:
            count["n"] += 1
            if count["n"] == target:
                act()
            return real_evaluate(*args, **kwargs)

        eval_checkpoint.evaluate_success = evaluate  # type: ignore[assignment]
        return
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
                if error is not None:
                    raise OSError(error, os.strerror(error), path)
                act()
            real_fsync(fd)

        os.fsync = fsync
    elif kind == "rename":
        real_rename = os.rename

        def rename(src: Any, dst: Any, *args: Any, **kwargs: Any) -> None:
            if reached(os.fspath(src)):
                act()
            real_rename(src, dst, *args, **kwargs)

        os.rename = rename  # type: ignore[assignment]
    else:
        raise ValueError(f"unknown fault point {point!r}: fsync:FILE:N:half|whole, rename:checkpoint.tmp:N, eval:N or time:F")


def _child(point: str, argv: Sequence[str]) -> int:
    from sb3_vds import train

    _arm(point)
    return train.main(argv)


# The parent: one trial --------------------------------------------------------------------------------------


@dataclass
class Trial:
    """One fault and its resumes.

    :param point: the instant
    :param interrupted: the fault took effect: the process died of SIGKILL, stopped on the signal with 130/143, or
        exited 1 on the failed write (False: it finished before reaching the instant); a concurrent ``--resume``:
        it was refused
    :param resumes: ``--resume`` commands until the run finished
    :param ok: every check passed
    :param problem: what failed, else ""
    :param seconds: the trial's wall-clock
    """

    point: str
    interrupted: bool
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


#: Uninterrupted runs timed for the kills from outside (``time:``): their fastest wall-clock is the reference's.
TIMED_REFERENCES = 3


def reference_run(work: str, timed: bool = False) -> Reference:
    """Train the same run uninterrupted, in ``work``; ``timed``: :data:`TIMED_REFERENCES` times, the fastest's
    wall-clock."""
    durations = []
    for repeat in range(TIMED_REFERENCES if timed else 1):
        log_dir = os.path.join(work, f"reference{repeat or ''}")
        start = time.perf_counter()
        subprocess.run(_command(log_dir), check=True, env=_env(), cwd=ROOT, capture_output=True, text=True)
        durations.append(time.perf_counter() - start)
    log_dir = os.path.join(work, "reference")
    steps = [int(row["timesteps"]) for row in _rows(os.path.join(log_dir, "evaluations.csv"))]
    return Reference(steps, _progress_steps(log_dir), min(durations))


def _timed(points: Sequence[str]) -> bool:
    """Whether any of ``points`` kills from outside at a fraction of the reference's time."""
    return any(point.split(":")[0] == "time" or ":time:" in point for point in points)


def _expected_code(point: str) -> int:
    head = point.split(":")[0]
    if head in SIGNAL_KINDS:
        return SIGNAL_KINDS[head][2]
    return WRITE_FAILED_CODE if head == "oserror" else -signal.SIGKILL


def _start_and_interrupt(point: str, log_dir: str, reference: Reference) -> tuple[int, str]:
    """Run the command; at ``point``'s instant send the fault (from inside, or from outside for ``time:``)."""
    head, _, rest = point.partition(":")
    outside = point if head == "time" else rest if rest.startswith("time:") else None
    if outside is None:
        child = [sys.executable, "-m", "benchmarks.fault_injection", "--child", point, "--", *_command(log_dir)[3:]]
        status = subprocess.run(child, env=_env(), cwd=ROOT, capture_output=True, text=True)
        return status.returncode, status.stderr
    signum, times, _ = SIGNAL_KINDS.get(head, (signal.SIGKILL, 1, 0))
    process = subprocess.Popen(_command(log_dir), env=_env(), cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        _, err = process.communicate(timeout=float(outside.split(":")[1]) * reference.seconds)
    except subprocess.TimeoutExpired:
        for _ in range(times):
            process.send_signal(signum)
            time.sleep(0.2)
        _, err = process.communicate()
    return process.returncode, err


def _stop_problem(point: str, code: int, err: str, log_dir: str) -> str:
    """What is wrong with how an interrupted run stopped ('' if nothing): its one line, its checkpoint."""
    from sb3_vds.tools.run_dir import RunDirectory

    lines = [line for line in err.strip().splitlines() if line.strip()]
    if "Traceback" in err:
        return f"exit {code} with a traceback: {lines[-1:]}"
    head = point.split(":")[0]
    run_dir = RunDirectory(log_dir)
    if head in ("sigint", "sigterm"):
        meta = run_dir.read_checkpoint_meta()
        name = signal.Signals(SIGNAL_KINDS[head][0]).name
        expected = f"{name}: stopped at {None if meta is None else meta['timesteps']} steps with a checkpoint; continue with"
        if not lines or not lines[-1].startswith(expected) or not lines[-1].endswith("--resume"):
            return f"the last line is {lines[-1:]}, not {expected!r}..."
    elif head == "sigint2":
        if not lines or "again: aborting now" not in lines[-1]:
            return f"the last line is {lines[-1:]}, not the abort's"
    elif head == "oserror":
        if len(lines) != 1 or not re.search(r": error: cannot write .*(No space left|Read-only)", lines[0]):
            return f"stderr is {lines}, not one line naming the file"
        if os.path.exists(run_dir.checkpoint + ".tmp"):
            return "checkpoint.tmp/ was left behind"
    return ""


def run_trial(point: str, work: str, reference: Reference) -> Trial:
    """Interrupt a run at ``point``, resume it until it finishes, and check it against ``reference``."""
    from sb3_vds.tools.run_dir import RunDirectory

    start = time.perf_counter()
    log_dir = os.path.join(work, point.replace(":", "_"))
    shutil.rmtree(log_dir, ignore_errors=True)
    if point.startswith("concurrent:"):
        return _concurrent_trial(point, log_dir, reference, start)
    code, err = _start_and_interrupt(point, log_dir, reference)
    head = point.split(":")[0]
    # A signal from outside that comes while Python is still importing the CLI (before its handlers): the process
    # dies of it (143 to a shell), having written nothing to lose; the resume must still give every row.
    early = head in SIGNAL_KINDS and code == -SIGNAL_KINDS[head][0]
    interrupted = code == _expected_code(point) or early
    stopped_itself = head in SIGNAL_KINDS or head == "oserror"  # (a SIGKILL leaves no last words to check)
    problem = _stop_problem(point, code, err, log_dir) if interrupted and stopped_itself and not early else ""
    if early and (_rows(os.path.join(log_dir, "evaluations.csv")) or RunDirectory(log_dir).read_checkpoint_meta()):
        problem = f"died of the signal (exit {code}) after it had written results"
    before = _rows(os.path.join(log_dir, "evaluations.csv"))
    meta = RunDirectory(log_dir).read_checkpoint_meta() if interrupted else None
    covered = [row for row in before if meta is not None and int(row["timesteps"]) <= int(meta["timesteps"])]
    resumes = 0
    while interrupted and not problem and resumes < 3:
        resumes += 1
        status = subprocess.run(_command(log_dir, "--resume"), env=_env(), cwd=ROOT, capture_output=True, text=True)
        if status.returncode == 0:
            break
        problem = f"--resume exited {status.returncode}: {status.stderr.strip().splitlines()[-1:]}"
    else:
        if interrupted and not problem:
            problem = "the run did not finish after 3 resumes"
    problem = problem or _check_rows(log_dir, reference, covered)
    return Trial(point, interrupted, resumes, interrupted and not problem, problem, time.perf_counter() - start)


def _check_rows(log_dir: str, reference: Reference, covered: list[dict[str, str]]) -> str:
    after = _rows(os.path.join(log_dir, "evaluations.csv"))
    steps = [int(row["timesteps"]) for row in after]
    if steps != reference.eval_steps:
        return f"evaluation rows at {steps}, not {reference.eval_steps}"
    if after[: len(covered)] != covered:
        return "rows the checkpoint covered changed"
    if _progress_steps(log_dir) != reference.progress_steps:
        return f"progress.csv logs steps {_progress_steps(log_dir)}, not {reference.progress_steps}"
    return _check_outputs(log_dir)


@contextlib.contextmanager
def paused(process: subprocess.Popen) -> Iterator[None]:
    """``process`` stopped (SIGSTOP) inside the block, continued (SIGCONT) after it; nothing if it has exited.

    For a run raced against other CLI processes: they import torch before they reach the run's lock, and on a
    slow machine the run would otherwise finish first. A stopped process keeps its lock."""
    process.send_signal(signal.SIGSTOP)
    try:
        yield
    finally:
        process.send_signal(signal.SIGCONT)


def _concurrent_trial(point: str, log_dir: str, reference: Reference, start: float) -> Trial:
    """Once the run has written its ``n``-th evaluation row, start a ``--resume`` of its directory: refused (rc 2,
    one line naming the run's pid); the run finishes with every row once."""
    process = subprocess.Popen(_command(log_dir), env=_env(), cwd=ROOT, stderr=subprocess.DEVNULL)
    rows = int(point.split(":")[1])
    deadline = time.monotonic() + 20 * reference.seconds
    while len(_rows(os.path.join(log_dir, "evaluations.csv"))) < rows and process.poll() is None:
        if time.monotonic() > deadline:
            break
        time.sleep(0.05)
    running = process.poll() is None
    with paused(process):
        second = subprocess.run(_command(log_dir, "--resume"), env=_env(), cwd=ROOT, capture_output=True, text=True)
    code = process.wait()
    lines = second.stderr.strip().splitlines()
    refused = running and second.returncode == 2 and len(lines) == 1 and f"is in use by process {process.pid}" in lines[0]
    problem = "" if refused else f"the second process exited {second.returncode}: {lines[-1:]}"
    if not problem and code != 0:
        problem = f"the run exited {code}"
    problem = problem or _check_rows(log_dir, reference, [])
    return Trial(point, refused, 0, refused and not problem, problem, time.perf_counter() - start)


def _check_outputs(log_dir: str) -> str:
    """'' when the summary covers the budget and the final model loads with its curriculum, else what failed."""
    from stable_baselines3 import DDPG

    from sb3_vds import VDSCallback
    from sb3_vds.tools.experiment import make_train_env
    from sb3_vds.tools.run_dir import RunDirectory

    run_dir = RunDirectory(log_dir)
    if not os.path.exists(run_dir.file("summary.json")):
        return "no summary.json"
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


def run_trials(
    points: Sequence[str], work: str, jobs: int = 1, on_trial: Callable[[list[Trial]], None] | None = None
) -> list[Trial]:
    """Every trial of ``points`` in ``work``, ``jobs`` at a time, after the uninterrupted reference run.

    :param on_trial: called with the trials so far after each one ends, in the order of ``points``
    """
    reference = reference_run(work, timed=_timed(points))
    trials: list[Trial] = []
    with ThreadPoolExecutor(jobs) as pool:
        for trial in pool.map(lambda point: run_trial(point, work, reference), points):
            trials.append(trial)
            if on_trial is not None:
                on_trial(trials)
    return trials


def write_results(trials: Sequence[Trial], path: str) -> None:
    """One CSV row per trial."""
    from sb3_vds.tools.run_dir import atomic_write

    def write(file: Any) -> None:
        writer = csv.writer(file, lineterminator="\n")
        writer.writerow(["point", "interrupted", "resumes", "ok", "problem", "seconds"])
        for trial in trials:
            writer.writerow([trial.point, trial.interrupted, trial.resumes, trial.ok, trial.problem, f"{trial.seconds:.1f}"])

    atomic_write(path, write)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.fault_injection [--points kill|signals]``: every instant of :func:`all_points` or
    :data:`SIGNAL_POINTS`, or ``--child`` (internal)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--child"]:
        return _child(argv[1], argv[3:])
    parser = CommandLineParser(prog="python -m benchmarks.fault_injection", description=__doc__.split("\n")[0])
    parser.add_argument("--points", default="kill", choices=sorted(POINT_SETS), help="SIGKILLs, or signals/writes/locks")
    parser.add_argument("--output", default=None, help="default: benchmarks/results/<the set's file>")
    parser.add_argument("--limit", type=positive_int, default=None, help="only the first N instants")
    parser.add_argument("--jobs", type=positive_int, default=1, help="trials at a time")
    args = parser.parse_args(argv)
    make_points, name = POINT_SETS[args.points]
    args.output = args.output or os.path.join(ROOT, "benchmarks", "results", name)
    points = make_points()[: args.limit]
    start = time.perf_counter()

    def report(trials: list[Trial]) -> None:
        trial = trials[-1]
        print(
            f"{trial.point}: interrupted={trial.interrupted} resumes={trial.resumes} ok={trial.ok} {trial.problem}", flush=True
        )
        write_results(trials, args.output)

    with tempfile.TemporaryDirectory() as work:
        trials = run_trials(points, work, args.jobs, on_trial=report)
    ok = sum(trial.ok for trial in trials)
    seconds = time.perf_counter() - start
    print(f"{ok}/{len(trials)} trials ended with the uninterrupted run's set of rows in {seconds:.0f} s: {args.output}")
    return 0 if ok == len(trials) else 1


if __name__ == "__main__":
    sys.exit(main())
