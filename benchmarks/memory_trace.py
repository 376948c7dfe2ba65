"""Memory trace: a real ``python -m sb3_vds.train`` run, its RSS and open files sampled at a fixed interval.

The run (MazeA-v0, DDPG+HER+VDS at the CLI's defaults, one torch thread, a checkpoint every ``--checkpoint-freq``
steps) trains until ``--minutes`` have passed; every ``--interval`` seconds the trace records the run's step (from
its ``progress.csv``), the resident memory of the process and of its children (the ensemble's worker) from
``/proc/<pid>/status``, and the number of open file descriptors. It writes one CSV row per sample and a plot::

    python -m benchmarks.memory_trace --minutes 30 --interval 30
    # benchmarks/results/memory_trace.csv, benchmarks/plots/memory_trace.png

Linux only (``/proc``).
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
from typing import Any

from sb3_vds.tools.arguments import CommandLineParser, non_negative_int

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIELDS = ("seconds", "timesteps", "rss_mb", "children_rss_mb", "open_files", "checkpoints")


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as file:
        for line in file:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as file:
            return [int(child) for child in file.read().split()]
    except OSError:
        return []


def _last_step(log_dir: str) -> int:
    path = os.path.join(log_dir, "progress.csv")
    try:
        with open(path, newline="") as file:
            rows = list(csv.DictReader(file))
    except OSError:
        return 0
    steps = [int(float(row["time/total_timesteps"])) for row in rows if row.get("time/total_timesteps")]
    return max(steps, default=0)


def _checkpoints(log_dir: str) -> int:
    from sb3_vds.tools.run_dir import RunDirectory

    meta = RunDirectory(log_dir).read_checkpoint_meta()
    return 0 if meta is None else int(meta["timesteps"])


def trace(minutes: float, interval: float, checkpoint_freq: int, log_dir: str) -> list[dict[str, Any]]:
    """Train the run in ``log_dir`` for ``minutes`` and sample it every ``interval`` seconds.

    :return: the samples (``FIELDS``; ``checkpoints`` is the step of the newest checkpoint)
    """
    command = [
        *(sys.executable, "-m", "sb3_vds.train", "--env", "MazeA-v0", "--curriculum", "vds"),
        *("--timesteps", "10000000", "--checkpoint-freq", str(checkpoint_freq), "--log-dir", log_dir),
        *("--no-progress-bar", "--no-tensorboard", "--verbose", "0"),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    process = subprocess.Popen(command, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
    start = time.monotonic()
    samples: list[dict[str, Any]] = []
    try:
        while time.monotonic() - start < minutes * 60 and process.poll() is None:
            children = _children(process.pid)
            samples.append(
                {
                    "seconds": round(time.monotonic() - start, 1),
                    "timesteps": _last_step(log_dir),
                    "rss_mb": round(_rss_mb(process.pid), 1),
                    "children_rss_mb": round(sum(_rss_mb(child) for child in children), 1),
                    "open_files": len(os.listdir(f"/proc/{process.pid}/fd")),
                    "checkpoints": _checkpoints(log_dir),
                }
            )
            print(",".join(str(samples[-1][key]) for key in FIELDS), flush=True)
            time.sleep(interval)
    finally:
        process.send_signal(signal.SIGTERM)  # stops with a checkpoint
        process.wait()
    return samples


def plot(samples: Sequence[dict[str, Any]], path: str) -> None:
    """RSS and open files against the run's steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_vds.tools.plot import save_figure

    fig, (memory, files) = plt.subplots(1, 2, figsize=(10, 3.5))
    steps = [sample["timesteps"] for sample in samples]
    memory.plot(steps, [sample["rss_mb"] for sample in samples], label="training process")
    memory.plot(steps, [sample["children_rss_mb"] for sample in samples], label="ensemble worker")
    memory.set_xlabel("env steps")
    memory.set_ylabel("RSS (MB)")
    memory.legend()
    files.plot(steps, [sample["open_files"] for sample in samples])
    files.set_xlabel("env steps")
    files.set_ylabel("open file descriptors")
    fig.suptitle(f"MazeA-v0 VDS: {samples[-1]['seconds'] / 60:.0f} minutes, a sample every {samples[1]['seconds']:.0f} s")
    fig.tight_layout()
    save_figure(fig, path, dpi=80)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.memory_trace``."""
    parser = CommandLineParser(prog="python -m benchmarks.memory_trace", description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--interval", type=float, default=30.0, help="seconds between samples")
    parser.add_argument("--checkpoint-freq", type=non_negative_int, default=200)
    parser.add_argument("--output", default=os.path.join(ROOT, "benchmarks", "results", "memory_trace.csv"))
    parser.add_argument("--plot", default=os.path.join(ROOT, "benchmarks", "plots", "memory_trace.png"))
    args = parser.parse_args(argv)
    from sb3_vds.tools.run_dir import atomic_write

    work = tempfile.mkdtemp()
    try:
        samples = trace(args.minutes, args.interval, args.checkpoint_freq, os.path.join(work, "run"))
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def write(file: Any) -> None:
        writer = csv.DictWriter(file, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(samples)

    atomic_write(args.output, write)
    if args.plot:
        plot(samples, args.plot)
    first, last = samples[0], samples[-1]
    print(
        f"{len(samples)} samples over {last['seconds'] / 60:.1f} min, {last['timesteps']} steps: RSS {first['rss_mb']} -> "
        f"{last['rss_mb']} MB, open files {first['open_files']} -> {last['open_files']}: {args.output}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
