"""Seconds of one training cycle of VDS's value ensemble in float32 and bfloat16, side by side in one process.

    python -m benchmarks.ensemble_precision --env FetchPush-v4 --ensemble-preset authors-fetch --repeats 5
    python -m benchmarks.ensemble_precision --env MazeB-v0 --ensemble-preset authors-maze --repeats 5

One cycle is :meth:`~sb3_vds.curricula.vds.ensemble.QEnsemble.train_steps` on as many batches as the preset trains
per cycle (its ``updates_per_step`` times the configuration's 40 policy updates per cycle), each ``ensemble_size``
times its ``batch_size`` transitions, bootstrapping with the default configuration's actor (3 x 256). The four
ensembles (actor and members each in float32 or bfloat16) start from the same weights and train on the same
batches, drawn from the env's observation space (the arithmetic does not depend on the values); ``--repeats``
rounds of all four, one torch thread, so that a slow spell of the machine falls on each alike. A row per
precision: the median cycle, the range, and the float32 cycle's median over it. Results go to
``benchmarks/results/ensemble_precision.csv``; ``python -m benchmarks.report`` puts them into RESULTS.md.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

import sb3_vds  # noqa: F401  (registers the mazes)
from sb3_vds import __version__
from sb3_vds.curricula.vds.ensemble import QEnsemble
from sb3_vds.her.presets import ENSEMBLE_DEFAULTS, ENSEMBLE_PRESETS, GRADIENT_STEPS_PER_CYCLE, NET_ARCH
from sb3_vds.tools.arguments import CommandLineParser, positive_int
from sb3_vds.tools.machine import cpu_bfloat16, cpu_model

from .cost import measurement, running_processes
from .result_rows import replace_rows, show_rows

HERE = os.path.dirname(os.path.abspath(__file__))
FIELDS = (
    "sb3_vds",
    "env",
    "ensemble_preset",
    "updates_per_cycle",
    "rows_per_member",
    "actor_precision",
    "member_precision",
    "repeats",
    "cycle_seconds",
    "cycle_seconds_range",
    "float32_over_this",
    "cpu",
    "cpu_bfloat16",
    "other_running",
    "command",
)
#: The compared ensembles as (actor precision, member precision), float32 first.
PRECISIONS = (("float32", "float32"), ("bfloat16", "float32"), ("float32", "bfloat16"), ("bfloat16", "bfloat16"))


def _batches(space: gym.spaces.Dict, action_dim: int, rows: int, seed: int) -> DictReplayBufferSamples:
    rng = np.random.default_rng(seed)
    space.seed(seed)

    def observations() -> dict[str, th.Tensor]:
        rows_of = {key: np.stack([space[key].sample() for _ in range(rows)]) for key in space.spaces}
        return {key: th.as_tensor(value, dtype=th.float32) for key, value in rows_of.items()}

    return DictReplayBufferSamples(
        observations=observations(),
        actions=th.as_tensor(rng.uniform(-1, 1, size=(rows, action_dim)), dtype=th.float32),
        next_observations=observations(),
        dones=th.zeros(rows, 1),
        rewards=-th.as_tensor(rng.uniform(size=(rows, 1)) < 0.7, dtype=th.float32),
        discounts=None,
    )


def measure(env_id: str, ensemble_preset: str, repeats: int = 3, seed: int = 0) -> list[dict[str, object]]:
    """The rows of ``ensemble_precision.csv`` for ``env_id`` and ``ensemble_preset``, one per :data:`PRECISIONS`."""
    settings = {**ENSEMBLE_DEFAULTS, **ENSEMBLE_PRESETS[ensemble_preset]}
    updates = round(float(settings["updates_per_step"]) * GRADIENT_STEPS_PER_CYCLE)
    k, n = int(settings["ensemble_size"]), int(settings["batch_size"])
    th.set_num_threads(1)
    th.manual_seed(seed)
    env = gym.make(env_id)
    model = DDPG("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, policy_kwargs={"net_arch": list(NET_ARCH)})
    kwargs = {"ensemble_size": k, "hidden_sizes": tuple(settings["hidden_sizes"]), "init": settings["init"]}
    ensembles = [
        QEnsemble(model.policy, gamma=model.gamma, actor_precision=actor, member_precision=member, **kwargs)
        for actor, member in PRECISIONS
    ]
    for ensemble in ensembles[1:]:
        ensemble.load_state_dict(ensembles[0].state_dict())
    batches = _batches(env.observation_space, int(np.prod(env.action_space.shape)), updates * k * n, seed)  # type: ignore[arg-type]
    env.close()
    for ensemble in ensembles:  # warm-up: oneDNN's kernels, the allocator
        ensemble.train_steps(batches, updates)
    seconds: list[list[float]] = [[] for _ in ensembles]
    others: list[int] = []
    for _ in range(repeats):
        for i, ensemble in enumerate(ensembles):
            start = time.perf_counter()
            ensemble.train_steps(batches, updates)
            seconds[i].append(time.perf_counter() - start)
            running = running_processes()
            if running is not None:
                others.append(running - 1)
    base = float(np.median(seconds[0]))
    command = f"python -m benchmarks.ensemble_precision --env {env_id} --ensemble-preset {ensemble_preset} --repeats {repeats}"
    return [
        {
            "sb3_vds": __version__,
            "env": env_id,
            "ensemble_preset": ensemble_preset,
            "updates_per_cycle": updates,
            "rows_per_member": n,
            "actor_precision": actor,
            "member_precision": member,
            "repeats": repeats,
            "cycle_seconds": round(float(np.median(times)), 3),
            "cycle_seconds_range": f"{min(times):.3f}-{max(times):.3f}",
            "float32_over_this": round(base / float(np.median(times)), 2),
            "cpu": cpu_model(),
            "cpu_bfloat16": cpu_bfloat16(),
            # Other runnable processes, on average over the cycles (a grid's runs beside the measurement).
            "other_running": round(sum(others) / len(others), 1) if others else "",
            "command": command,
        }
        for (actor, member), times in zip(PRECISIONS, seconds, strict=True)
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.ensemble_precision``: the rows of one env and preset, replacing the rows of ``--output``
    that the same command measured with this sb3_vds version on this CPU."""
    parser = CommandLineParser(prog="python -m benchmarks.ensemble_precision", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="FetchPush-v4")
    parser.add_argument("--ensemble-preset", default="authors-fetch", choices=sorted(ENSEMBLE_PRESETS))
    parser.add_argument("--repeats", type=positive_int, default=3, help="rounds of the four ensembles; rows give the median")
    parser.add_argument("--output", default=os.path.join(HERE, "results", "ensemble_precision.csv"))
    args = parser.parse_args(argv)
    new = measure(args.env, args.ensemble_preset, args.repeats)
    show_rows(new, FIELDS)
    replace_rows(args.output, FIELDS, new, key=measurement)
    return 0


if __name__ == "__main__":
    sys.exit(main())
