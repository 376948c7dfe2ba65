"""Wall-clock cost of a curriculum: HER+VDS (or +MEGA, +OMEGA) against the same HER run, side by side.

    python -m benchmarks.cost --env MazeA-v0 FetchPush-v4 --timesteps 20000
    python -m benchmarks.cost --env MazeA-v0 --timesteps 10000 --vds-args "--ensemble-updates-per-step 1"
    python -m benchmarks.cost --algo sac --env MazeB-v0 --timesteps 10000
    python -m benchmarks.cost --curriculum mega --env MazeB-v0 --timesteps 10000
    python -m benchmarks.cost --env MazeB-v0 --timesteps 10000 --repeats 3    # the median of 3 pairs
    python -m benchmarks.cost --env FetchPush-v4 --timesteps 10000 --ensemble-preset authors-fetch

For each env both runs start at the same time as separate processes (1 torch thread each), so that they
share the machine alike and neither has a spare core: the VDS run's ensemble updates run in its training
loop (``--background-updates off``). The ratio of their training wall-clock is the cost of the curriculum,
and the curriculum run's breakdown says where it goes: its own training (VDS's ensemble updates, MEGA's
density refits), scoring candidates (policy + ensemble or critic passes), drawing candidates, setting goals
(IPC with SubprocVecEnv). ``python -m benchmarks.speed`` measures the runs alone, where VDS's updates run
on the core the policy leaves free. Results go to ``benchmarks/results/cost.csv``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

from sb3_vds import __version__
from sb3_vds.her.presets import ALGORITHMS, CURRICULA, ENSEMBLE_PRESETS
from sb3_vds.tools.arguments import positive_int
from sb3_vds.tools.machine import cpu_bfloat16, cpu_model
from sb3_vds.tools.run_dir import RunDirectory, rename_counters

from .result_rows import replace_rows

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

FIELDS = (
    "sb3_vds",
    "curriculum",
    "algo",
    "env",
    "vec_env",
    "timesteps",
    "ensemble_preset",
    "her_seconds",
    "curriculum_seconds",
    "ratio",
    "curriculum_update_seconds",
    "scoring_seconds",
    "candidate_seconds",
    "set_goal_seconds",
    "repeats",
    "ratio_range",
    "cpu",
    "cpu_bfloat16",
    "other_running",
    "command",
)
#: Seconds between two counts of the processes running beside a pair.
SAMPLE_SECONDS = 2.0
#: Columns that cost.csv files of sb3_vds < 0.5.3 name otherwise (they were named after VDS alone).
RENAMED_COLUMNS = {"vds_seconds": "curriculum_seconds", "ensemble_update_seconds": "curriculum_update_seconds"}


def measure(
    env_id: str,
    timesteps: int,
    ensemble_preset: str,
    vec_env: str,
    extra: Sequence[str] = (),
    vds_args: Sequence[str] = (),
    algo: str = "ddpg",
    curriculum: str = "vds",
    repeats: int = 1,
) -> dict[str, object]:
    """Train HER and HER+``curriculum`` side by side, ``repeats`` pairs one after the other; return the row of
    ``cost.csv``: the seconds and ratio of the pair with the median ratio, and the range of the pairs' ratios.

    :param env_id: the env
    :param timesteps: env steps of each run
    :param ensemble_preset: a name of :data:`sb3_vds.her.presets.ENSEMBLE_PRESETS` (``--ensemble-preset`` of the CLI)
    :param vec_env: ``dummy`` or ``subproc``
    :param extra: CLI arguments of both runs
    :param vds_args: CLI arguments of the VDS run only (ensemble settings)
    :param algo: the algorithm of both runs (``--algo`` of the CLI)
    :param curriculum: the compared run's curriculum (``--curriculum`` of the CLI): vds, mega or omega
    :param repeats: pairs to train
    """
    pairs = [_pair(env_id, timesteps, ensemble_preset, vec_env, extra, vds_args, algo, curriculum) for _ in range(repeats)]
    ratios = [vds["wall_seconds"] / her["wall_seconds"] for her, vds, _ in pairs]
    her, vds, _ = pairs[sorted(range(repeats), key=ratios.__getitem__)[(repeats - 1) // 2]]
    others = [other for _, _, other in pairs if other is not None]
    return {
        "sb3_vds": __version__,
        "curriculum": curriculum,
        "algo": algo,
        "env": env_id,
        "vec_env": vec_env,
        "timesteps": timesteps,
        "ensemble_preset": " ".join([ensemble_preset, *vds_args]) if curriculum == "vds" else "",
        "her_seconds": round(her["wall_seconds"], 1),
        "curriculum_seconds": round(vds["wall_seconds"], 1),
        "ratio": round(vds["wall_seconds"] / her["wall_seconds"], 3),
        "curriculum_update_seconds": round(vds["curriculum_update_seconds"], 2),
        "scoring_seconds": round(vds["curriculum_scoring_seconds"], 2),
        "candidate_seconds": round(vds["curriculum_candidates_seconds"], 2),
        "set_goal_seconds": round(vds["curriculum_set_goal_seconds"], 2),
        "repeats": repeats,
        "ratio_range": f"{min(ratios):.3f}-{max(ratios):.3f}" if repeats > 1 else "",
        "cpu": cpu_model(),
        "cpu_bfloat16": cpu_bfloat16(),
        # Other processes that competed for the cores, on average over the pairs (e.g. a grid's runs beside them).
        "other_running": round(sum(others) / len(others), 1) if others else "",
        "command": " ".join(["python", "-m", "benchmarks.cost"] + (["--algo", algo] if algo != "ddpg" else [])
                            + (["--curriculum", curriculum] if curriculum != "vds" else [])
                            + ["--env", env_id, "--timesteps", str(timesteps)]
                            + (["--ensemble-preset", ensemble_preset] if curriculum == "vds" else [])
                            + ["--vec-env", vec_env]
                            + (["--vds-args", shlex.quote(" ".join(vds_args))] if vds_args else [])
                            + (["--repeats", str(repeats)] if repeats > 1 else [])),
    }  # fmt: skip


def running_processes() -> int | None:
    """How many processes are runnable right now, this one included (``/proc/loadavg``'s fourth field); None where
    the system does not say."""
    try:
        with open("/proc/loadavg") as file:
            return int(file.read().split()[3].split("/")[0])
    except (OSError, IndexError, ValueError):
        return None


def _pair(
    env_id: str,
    timesteps: int,
    ensemble_preset: str,
    vec_env: str,
    extra: Sequence[str],
    vds_args: Sequence[str],
    algo: str,
    curriculum: str,
) -> tuple[dict[str, Any], dict[str, Any], float | None]:
    """One pair of :func:`measure`: the HER run's summary, the curriculum run's, and how many other processes were
    runnable beside them on average (sampled every :data:`SAMPLE_SECONDS`; None where the system does not say)."""
    with tempfile.TemporaryDirectory() as tmp:
        base = [
            sys.executable, "-m", "sb3_vds.train", "--env", env_id, "--algo", algo, "--timesteps", str(timesteps),
            "--eval-freq", str(timesteps), "--eval-episodes", "10", "--no-progress-bar", "--no-tensorboard",
            "--checkpoint-freq", "0", "--vec-env", vec_env, "--verbose", "0", *extra,
        ]  # fmt: skip
        commands = {
            "her": [*base, "--curriculum", "uniform", "--log-dir", os.path.join(tmp, "her")],
            "vds": [
                *base,
                "--curriculum",
                curriculum,
                *(
                    ["--ensemble-preset", ensemble_preset, "--background-updates", "off", *vds_args]
                    if curriculum == "vds"
                    else []
                ),
                "--log-dir",
                os.path.join(tmp, "vds"),
            ],
        }
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
        logs = {name: open(os.path.join(tmp, f"{name}.stderr"), "w+") for name in commands}
        processes: dict[str, subprocess.Popen] = {}
        try:
            for name, command in commands.items():
                processes[name] = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=logs[name])
            samples = []
            while any(process.poll() is None for process in processes.values()):
                running = running_processes()
                if running is not None:
                    # Less this process (reading the file) and the pair's runs still training.
                    samples.append(max(0, running - 1 - sum(p.poll() is None for p in processes.values())))
                time.sleep(SAMPLE_SECONDS)
            summaries = {}
            for name, process in processes.items():
                if process.returncode != 0:
                    logs[name].seek(0)
                    raise RuntimeError(f"{name} run failed:\n{logs[name].read()[-3000:]}")
                summaries[name] = RunDirectory(os.path.join(tmp, name)).read_summary()
        finally:
            for process in processes.values():  # a failed or interrupted pair leaves no run behind
                if process.poll() is None:
                    process.kill()
                    process.wait()
            for log in logs.values():
                log.close()
    return summaries["her"], summaries["vds"], (sum(samples) / len(samples) if samples else None)


def read_rows(path: str) -> list[dict[str, str]]:
    """The rows of a cost.csv under the current column names (none when there is no file yet).

    :param path: the file
    :return: its rows; a file holding a column under both its old and its current name is refused
    """
    if not os.path.exists(path):
        return []
    with open(path, newline="") as file:
        return [rename_counters(row, RENAMED_COLUMNS, f"{path}'s columns") for row in csv.DictReader(file)]


def measurement(row: dict[str, Any]) -> tuple[str, str, str]:
    """What a row of cost.csv (or ensemble_precision.csv) measured: its command, with the sb3_vds version and the CPU
    it ran on."""
    return (str(row["command"]), str(row["sb3_vds"]), str(row.get("cpu") or ""))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="ddpg", choices=ALGORITHMS)
    parser.add_argument("--curriculum", default="vds", choices=[c for c in CURRICULA if c != "uniform"])
    parser.add_argument("--env", nargs="+", default=["MazeA-v0", "FetchPush-v4"])
    parser.add_argument("--timesteps", type=int, default=20_000)
    presets = sorted(ENSEMBLE_PRESETS)
    parser.add_argument("--ensemble-preset", default="default", choices=presets, help="the VDS run's ensemble preset")
    # sb3_vds < 0.5's name, which the older rows of cost.csv record.
    parser.add_argument("--vds-preset", dest="ensemble_preset", choices=presets, help=argparse.SUPPRESS)
    parser.add_argument("--vec-env", default="dummy", choices=("dummy", "subproc"))
    parser.add_argument("--vds-args", default="", help='CLI arguments of the VDS run only, e.g. "--ensemble-batch-size 512"')
    parser.add_argument("--repeats", type=positive_int, default=1, help="pairs per env; the row gives the median pair")
    parser.add_argument("--output", default=os.path.join(HERE, "results", "cost.csv"))
    args = parser.parse_args(argv)
    vds_args = shlex.split(args.vds_args)
    earlier = read_rows(args.output)  # a damaged file is refused before minutes of measuring, not after
    rows = [
        measure(
            env_id,
            args.timesteps,
            args.ensemble_preset,
            args.vec_env,
            vds_args=vds_args,
            algo=args.algo,
            curriculum=args.curriculum,
            repeats=args.repeats,
        )
        for env_id in args.env
    ]
    # A measurement replaces only its own earlier one: the same command, version and CPU. Other versions' and
    # other machines' rows stay (the report's earlier-versions table and each grid's cost read them).
    replace_rows(args.output, FIELDS, rows, key=measurement, old=earlier)
    for row in rows:
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
