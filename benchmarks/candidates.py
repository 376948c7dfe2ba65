"""Cost of drawing VDS candidates on the 13 robotics tasks: vectorised samplers vs ``_sample_goal`` calls.

    python -m benchmarks.candidates --n 1000

For each task: time to draw N candidates with sb3_vds's vectorised sampler and with N calls of the env's
own ``_sample_goal``, and the env time of one episode (T random-action steps), so the share of an episode
that drawing candidates costs. Results go to ``benchmarks/results/candidate_sampling.csv``.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from collections.abc import Sequence
from typing import IO

import gymnasium as gym
import numpy as np

import sb3_vds  # noqa: F401  (registers gymnasium-robotics)
from benchmarks.grids import FETCH_TASKS, HAND_TASKS
from sb3_vds.envs.goal_sources import builtin_proposer, looped_goals
from sb3_vds.tools.run_dir import atomic_write

HERE = os.path.dirname(os.path.abspath(__file__))

FIELDS = ("env", "n_candidates", "vectorised_ms", "looped_ms", "episode_env_ms", "vectorised_share_of_episode")


def best_of(function, repeats: int) -> float:
    """Fastest of ``repeats`` timings, in milliseconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return 1000 * min(times)


def measure(env_id: str, n: int, repeats: int = 5) -> dict[str, object]:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    unwrapped = env.unwrapped
    sampler = builtin_proposer(env)
    assert sampler is not None
    rng = np.random.default_rng(0)
    vectorised = best_of(lambda: sampler(unwrapped, n, rng), repeats)
    looped = best_of(lambda: looped_goals(unwrapped, n, rng), 2)
    assert env.spec is not None and env.spec.max_episode_steps is not None, f"{env_id} has no TimeLimit"
    steps = env.spec.max_episode_steps

    def episode() -> None:
        env.reset()
        for _ in range(steps):
            env.step(env.action_space.sample())

    episode_ms = best_of(episode, 2)
    env.close()
    return {
        "env": env_id,
        "n_candidates": n,
        "vectorised_ms": round(vectorised, 3),
        "looped_ms": round(looped, 1),
        "episode_env_ms": round(episode_ms, 1),
        "vectorised_share_of_episode": round(vectorised / episode_ms, 5),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--env", nargs="*", default=[*FETCH_TASKS, *HAND_TASKS])
    parser.add_argument("--output", default=os.path.join(HERE, "results", "candidate_sampling.csv"))
    args = parser.parse_args(argv)
    rows = [measure(env_id, args.n) for env_id in args.env]
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)

    def write(file: IO[str]) -> None:
        writer = csv.DictWriter(file, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)

    atomic_write(args.output, write)
    for row in rows:
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
