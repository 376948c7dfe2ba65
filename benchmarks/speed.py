"""Env steps per second of plain SB3 DDPG+HER, sb3_vds's DDPG+HER and DDPG+HER+VDS at the paper's sizes.

    python -m benchmarks.speed --env MazeB-v0 FetchPush-v4 --timesteps 10000

The three runs of an env train in one invocation, one after the other, each alone on one torch thread with
the same budget, seed and evaluation (one at the end, excluded): ``--config sb3`` (SB3's ``MultiInputPolicy``,
3 x 256, batch 256, 40 gradient steps per cycle: the paper's sizes without the stabilisers), the default
configuration (``HerTD3Policy`` with the original HER's stabilisers, fused Adam) and the default with VDS.
Steps per second are training env steps over training wall-clock (``summary.json``'s ``wall_seconds``).
Results go to ``benchmarks/results/speed.csv``.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence

from sb3_vds.arguments import CommandLineParser, positive_int
from sb3_vds.run_dir import atomic_write

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
FIELDS = ("sb3_vds", "env", "timesteps", "method", "wall_seconds", "steps_per_second", "relative_to_sb3", "command")
#: The compared runs: their names and ``sb3_vds.train`` options.
METHODS = {
    "sb3 ddpg+her": ["--config", "sb3", "--curriculum", "uniform"],
    "sb3_vds ddpg+her": ["--curriculum", "uniform"],
    "sb3_vds ddpg+her+vds": ["--curriculum", "vds"],
}


def _version() -> str:
    with open(os.path.join(ROOT, "sb3_vds", "version.txt")) as file:
        return file.read().strip()


def measure(env_id: str, timesteps: int, seed: int = 0) -> list[dict[str, object]]:
    """Train the three methods of :data:`METHODS` on ``env_id`` one after the other; one row each."""
    rows: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, options in METHODS.items():
            command = [
                *("-m", "sb3_vds.train", "--env", env_id, *options, "--seed", str(seed), "--timesteps", str(timesteps)),
                *("--eval-freq", str(timesteps), "--eval-episodes", "10", "--checkpoint-freq", "0"),
                *("--no-progress-bar", "--no-tensorboard", "--verbose", "0", "--torch-threads", "1"),
            ]
            log_dir = os.path.join(tmp, name.replace(" ", "_"))
            env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
            subprocess.run(
                [sys.executable, *command, "--log-dir", log_dir], cwd=ROOT, env=env, check=True, capture_output=True
            )
            with open(os.path.join(log_dir, "summary.json")) as file:
                summary = json.load(file)
            seconds = float(summary["wall_seconds"])
            rows.append(
                {
                    "sb3_vds": _version(),
                    "env": env_id,
                    "timesteps": summary["timesteps"],
                    "method": name,
                    "wall_seconds": round(seconds, 1),
                    "steps_per_second": round(summary["timesteps"] / seconds, 1),
                    "command": " ".join(["python", *command]),
                }
            )
    base = float(rows[0]["steps_per_second"])  # type: ignore[arg-type]
    for row in rows:
        row["relative_to_sb3"] = round(float(row["steps_per_second"]) / base, 3)  # type: ignore[arg-type]
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.speed``: the rows of every ``--env``, appended to ``--output``."""
    parser = CommandLineParser(prog="python -m benchmarks.speed", description=__doc__.split("\n")[0])
    parser.add_argument("--env", nargs="+", default=["MazeB-v0", "FetchPush-v4"])
    parser.add_argument("--timesteps", type=positive_int, default=10_000)
    parser.add_argument("--output", default=os.path.join(HERE, "results", "speed.csv"))
    args = parser.parse_args(argv)
    old: list[dict[str, str]] = []
    if os.path.exists(args.output):
        with open(args.output, newline="") as file:
            old = list(csv.DictReader(file))
    new = [row for env_id in args.env for row in measure(env_id, args.timesteps)]
    for row in new:
        print(", ".join(f"{key}={row[key]}" for key in FIELDS if key != "command"), flush=True)

    def write(file: object) -> None:
        writer = csv.DictWriter(file, fieldnames=FIELDS, lineterminator="\n")  # type: ignore[arg-type]
        writer.writeheader()
        writer.writerows([*old, *new])

    atomic_write(args.output, write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
