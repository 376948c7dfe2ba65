"""Env steps per second of plain SB3 DDPG+HER, sb3_vds's DDPG+HER and DDPG+HER+VDS at the paper's sizes.

    python -m benchmarks.speed --env MazeB-v0 FetchPush-v4 --timesteps 10000
    python -m benchmarks.speed --algo sac --env MazeB-v0 --timesteps 5000

The runs of an env train in one invocation, one after the other (``--repeats`` rounds), each alone on one torch thread with the
same budget, seed and evaluation (one at the end, excluded): ``--config sb3`` (SB3's ``MultiInputPolicy``,
3 x 256, batch 256, 40 gradient steps per cycle: the paper's sizes without the stabilisers), the default
configuration (``HerTD3Policy`` with the original HER's stabilisers, fused Adam) and the default with VDS,
its ensemble's updates on the core the run leaves free (``--background-updates on``) and in its training
loop (``off``), as in ``python -m benchmarks.cost``'s side-by-side runs. Steps per second are training env
steps over training wall-clock (``summary.json``'s ``wall_seconds``). Results go to
``benchmarks/results/speed.csv``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence

import numpy as np

from sb3_vds import __version__
from sb3_vds.her.presets import ALGORITHMS
from sb3_vds.tools.arguments import CommandLineParser, positive_int

from .result_rows import replace_rows, show_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
FIELDS = (
    "sb3_vds",
    "env",
    "timesteps",
    "method",
    "repeats",
    "wall_seconds",
    "wall_seconds_range",
    "steps_per_second",
    "relative_to_sb3",
    "command",
)


def methods(algo: str = "ddpg") -> dict[str, list[str]]:
    """The compared runs of ``algo``: their names and ``python -m sb3_vds.train`` options."""
    return {
        f"sb3 {algo}+her": ["--algo", algo, "--config", "sb3", "--curriculum", "uniform"],
        f"sb3_vds {algo}+her": ["--algo", algo, "--curriculum", "uniform"],
        f"sb3_vds {algo}+her+vds, spare core": ["--algo", algo, "--curriculum", "vds", "--background-updates", "on"],
        f"sb3_vds {algo}+her+vds, in the loop": ["--algo", algo, "--curriculum", "vds", "--background-updates", "off"],
    }


def measure(env_id: str, timesteps: int, seed: int = 0, algo: str = "ddpg", repeats: int = 1) -> list[dict[str, object]]:
    """Train the methods of :func:`methods` on ``env_id`` one after the other, ``repeats`` rounds of all of
    them (so that a slow spell of the machine falls on every method alike); one row each, the median round."""
    walls: dict[str, list[float]] = {name: [] for name in methods(algo)}
    commands: dict[str, list[str]] = {}
    steps = 0
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(repeats):
            for name, options in methods(algo).items():
                command = [
                    *(
                        "-m",
                        "sb3_vds.train",
                        "--env",
                        env_id,
                        *options,
                        "--seed",
                        str(seed),
                        "--timesteps",
                        str(timesteps),
                    ),
                    *("--eval-freq", str(timesteps), "--eval-episodes", "10", "--checkpoint-freq", "0"),
                    *("--no-progress-bar", "--no-tensorboard", "--verbose", "0", "--torch-threads", "1"),
                ]
                safe = "".join(char if char.isalnum() or char == "+" else "_" for char in name)
                log_dir = os.path.join(tmp, f"{safe}_{round_}")
                env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
                subprocess.run(
                    [sys.executable, *command, "--log-dir", log_dir], cwd=ROOT, env=env, check=True, capture_output=True
                )
                with open(os.path.join(log_dir, "summary.json")) as file:
                    summary = json.load(file)
                walls[name].append(float(summary["wall_seconds"]))
                commands[name], steps = command, int(summary["timesteps"])
    rows: list[dict[str, object]] = []
    for name, seconds in walls.items():
        wall = float(np.median(seconds))
        rows.append(
            {
                "sb3_vds": __version__,
                "env": env_id,
                "timesteps": steps,
                "method": name,
                "repeats": repeats,
                "wall_seconds": round(wall, 1),
                "wall_seconds_range": f"{min(seconds):.1f}-{max(seconds):.1f}",
                "steps_per_second": round(steps / wall, 1),
                "command": " ".join(["python", *commands[name]]),
            }
        )
    base = float(rows[0]["steps_per_second"])  # type: ignore[arg-type]
    for row in rows:
        row["relative_to_sb3"] = round(float(row["steps_per_second"]) / base, 3)  # type: ignore[arg-type]
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.speed``: the rows of every ``--env``, appended to ``--output``."""
    parser = CommandLineParser(prog="python -m benchmarks.speed", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="ddpg", choices=ALGORITHMS)
    parser.add_argument("--env", nargs="+", default=["MazeB-v0", "FetchPush-v4"])
    parser.add_argument("--timesteps", type=positive_int, default=10_000)
    parser.add_argument("--repeats", type=positive_int, default=1, help="rounds of all methods; rows give the median")
    parser.add_argument("--output", default=os.path.join(HERE, "results", "speed.csv"))
    args = parser.parse_args(argv)
    new = [row for env_id in args.env for row in measure(env_id, args.timesteps, algo=args.algo, repeats=args.repeats)]
    show_rows(new, FIELDS)
    replace_rows(args.output, FIELDS, new, key=lambda row: row["command"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
