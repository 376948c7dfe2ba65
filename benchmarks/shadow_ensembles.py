"""Shadow value ensembles beside the one that chooses VDS's goals: the same batches, the same candidates.

    python -m benchmarks.shadow_ensembles --env MazeC-v0 --timesteps 20000 --ensemble-preset authors-maze \
        --shadow member_precision=bfloat16 --shadow init_seed=1

DDPG+HER+VDS (the default configuration, 2 envs, the ensemble of ``--ensemble-preset``, its updates in the training
loop) trains and chooses its goals. Each ``--shadow`` is an ensemble of the same settings but its overrides: a
:class:`~sb3_vds.curricula.vds.ensemble.QEnsemble` argument (``member_precision=bfloat16``) or ``init_seed=S``
(float32 members started from other weights, the spread between two ensembles that differ only by chance). A shadow
starts from the chooser's weights (unless ``init_seed``), is fed the same real transitions, trains on the chooser's
batches at each of its cycles and scores the chooser's candidates at each of its goal choices; it chooses nothing.

A row per ensemble: the share of p's mass (p = f(delta) / sum f, f the std) on candidates the env calls unreachable
(``is_reachable``: MazeC's walled-in centre), averaged over the choices, and the Pearson correlation of a shadow's
delta with the chooser's over each choice's candidates, averaged. Results go to
``benchmarks/results/shadow_ensembles.csv``; ``python -m benchmarks.report`` puts them into RESULTS.md.
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env

from sb3_vds import VDSCallback, VecGoalCurriculum, __version__, her_kwargs
from sb3_vds.curricula.vds.curriculum import VDSCurriculum
from sb3_vds.curricula.vds.ensemble import QEnsemble
from sb3_vds.her.presets import ENSEMBLE_PRESETS
from sb3_vds.tools.arguments import CommandLineParser, positive_int
from sb3_vds.tools.machine import cpu_model

from .result_rows import replace_rows, show_rows

HERE = os.path.dirname(os.path.abspath(__file__))
FIELDS = (
    "sb3_vds",
    "env",
    "seed",
    "timesteps",
    "ensemble_preset",
    "ensemble",
    "choices",
    "unreachable_candidates",
    "unreachable_mass",
    "correlation_with_chooser",
    "cpu",
    "command",
)
#: The settings a shadow may override beside QEnsemble's arguments.
SHADOW_ONLY = ("init_seed",)


def parse_shadow(text: str) -> dict[str, Any]:
    """``"member_precision=bfloat16,init_seed=1"`` -> its overrides (numbers as numbers).

    :param text: comma-separated ``name=value`` pairs
    :return: the overrides
    """
    overrides: dict[str, Any] = {}
    for pair in text.split(","):
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ValueError(f"--shadow {text!r}: use name=value pairs, e.g. member_precision=bfloat16")
        overrides[name.strip()] = int(value) if value.strip().lstrip("-").isdigit() else value.strip()
    return overrides


class ShadowedVDSCallback(VDSCallback):
    """A VDSCallback whose ensemble's training and scoring are repeated by shadow ensembles (see the module).

    :param shadows: each shadow's overrides
    :param kwargs: VDSCallback's arguments (the chooser's)
    """

    def __init__(self, shadows: Sequence[dict[str, Any]], **kwargs: Any) -> None:
        super().__init__(background_updates=False, **kwargs)
        self.shadow_overrides = list(shadows)
        self.shadows: list[QEnsemble] = []
        #: Per ensemble (chooser first), one value per env's goal choice.
        self.unreachable_mass: list[list[float]] = []
        self.correlations: list[list[float]] = []
        self.unreachable_candidates: list[float] = []

    def _setup(self, model: Any) -> VDSCurriculum:
        curriculum = super()._setup(model)
        chooser = self.ensemble
        assert chooser is not None
        settings = {
            "ensemble_size": self.ensemble_size,
            "hidden_sizes": self.hidden_sizes,
            "learning_rate": self.learning_rate,
            "tau": self.tau,
            "target_update": self.target_update,
            "init": self.init,
            "normalizer": self.normalizer,
            "return_range": chooser.return_range,
            "actor_precision": self.actor_precision,
            "member_precision": self.member_precision,
        }
        for overrides in self.shadow_overrides:
            unknown = set(overrides) - set(settings) - set(SHADOW_ONLY)
            if unknown:
                raise ValueError(f"--shadow: unknown settings {sorted(unknown)}: use {sorted({*settings, *SHADOW_ONLY})}.")
            init_seed = overrides.get("init_seed")
            arguments = {**settings, **{k: v for k, v in overrides.items() if k not in SHADOW_ONLY}}
            with th.random.fork_rng():  # the run's own torch stream stays as it is
                if init_seed is not None:
                    th.manual_seed(int(init_seed))
                shadow = QEnsemble(model.policy, gamma=model.gamma, **arguments)
            if init_seed is None:
                shadow.load_state_dict(chooser.state_dict())
            self.shadows.append(shadow)
        self.unreachable_mass = [[] for _ in range(1 + len(self.shadows))]
        self.correlations = [[] for _ in range(1 + len(self.shadows))]
        scorers = [VDSCurriculum(shadow, curriculum.n_candidates) for shadow in self.shadows]
        train_steps, update_normalizer = chooser.train_steps, chooser.update_normalizer
        disagreements = curriculum.disagreements

        def train_all(batches: Any, n_steps: int, policy: Any = None) -> tuple[list[float], float]:
            for shadow in self.shadows:
                shadow.train_steps(batches, n_steps, policy)
            return train_steps(batches, n_steps, policy)

        def normalize_all(observations: dict[str, np.ndarray]) -> None:
            for shadow in self.shadows:
                shadow.update_normalizer(observations)
            update_normalizer(observations)

        def score_all(observations: dict[str, np.ndarray], candidates: np.ndarray) -> th.Tensor:
            delta = disagreements(observations, candidates)
            others = [scorer.disagreements(observations, candidates) for scorer in scorers]
            self._record(candidates, delta, others)
            return delta

        chooser.train_steps = train_all  # type: ignore[method-assign]
        chooser.update_normalizer = normalize_all  # type: ignore[method-assign]
        curriculum.disagreements = score_all  # type: ignore[method-assign]
        return curriculum

    def _record(self, candidates: np.ndarray, delta: th.Tensor, others: list[th.Tensor]) -> None:
        goal_env = self.goal_env
        assert goal_env is not None
        flat = candidates.reshape(-1, candidates.shape[-1])
        reachable = np.asarray(goal_env.env_method("is_reachable", flat, indices=[0])[0]).reshape(candidates.shape[:2])
        self.unreachable_candidates.append(float(1.0 - reachable.mean()))
        chooser = delta.cpu().numpy()
        for i, values in enumerate([chooser, *(other.cpu().numpy() for other in others)]):
            for row, (weights, ok) in enumerate(zip(values, reachable, strict=True)):
                p = weights / weights.sum() if weights.sum() > 0 else np.full(len(weights), 1.0 / len(weights))
                self.unreachable_mass[i].append(float(p[~ok].sum()))
                self.correlations[i].append(float(np.corrcoef(values[row], chooser[row])[0, 1]))


def measure(
    env_id: str, timesteps: int, ensemble_preset: str, shadows: Sequence[str], seed: int = 0
) -> list[dict[str, object]]:
    """Train the chooser with its shadows; a row per ensemble (chooser first)."""
    th.set_num_threads(1)
    env = VecGoalCurriculum(make_vec_env(env_id, n_envs=2, seed=seed))
    if not env.has_attr("is_reachable"):
        raise ValueError(f"{env_id} has no is_reachable(goals): use a maze of sb3_vds (MazeC-v0 has unreachable goals).")
    model = DDPG(env=env, seed=seed, **her_kwargs("ddpg", env=env))
    callback = ShadowedVDSCallback([parse_shadow(text) for text in shadows], **ENSEMBLE_PRESETS[ensemble_preset])
    start = time.perf_counter()
    model.learn(timesteps, callback=callback)
    print(f"trained {timesteps} steps in {time.perf_counter() - start:.0f}s", flush=True)
    command = " ".join(
        [
            *("python -m benchmarks.shadow_ensembles --env", env_id, "--timesteps", str(timesteps), "--seed", str(seed)),
            *("--ensemble-preset", ensemble_preset, *(f"--shadow {shlex.quote(text)}" for text in shadows)),
        ]
    )
    return [
        {
            "sb3_vds": __version__,
            "env": env_id,
            "seed": seed,
            "timesteps": timesteps,
            "ensemble_preset": ensemble_preset,
            "ensemble": name,
            "choices": len(mass),
            "unreachable_candidates": round(float(np.mean(callback.unreachable_candidates)), 3),
            "unreachable_mass": round(float(np.mean(mass)), 3),
            "correlation_with_chooser": round(float(np.nanmean(correlation)), 3),
            "cpu": cpu_model(),
            "command": command,
        }
        for name, mass, correlation in zip(
            ["chooser", *shadows], callback.unreachable_mass, callback.correlations, strict=True
        )
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.shadow_ensembles``: the rows of one run, replacing those of the same command."""
    parser = CommandLineParser(prog="python -m benchmarks.shadow_ensembles", description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="MazeC-v0")
    parser.add_argument("--timesteps", type=positive_int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ensemble-preset", default="authors-maze", choices=sorted(ENSEMBLE_PRESETS))
    parser.add_argument("--shadow", action="append", default=[], help="a shadow's overrides, e.g. member_precision=bfloat16")
    parser.add_argument("--output", default=os.path.join(HERE, "results", "shadow_ensembles.csv"))
    args = parser.parse_args(argv)
    for text in args.shadow:
        try:
            parse_shadow(text)
        except ValueError as error:
            parser.error(str(error))
    new = measure(args.env, args.timesteps, args.ensemble_preset, args.shadow, args.seed)
    show_rows(new, FIELDS)
    replace_rows(args.output, FIELDS, new, key=lambda row: (row["command"], row["sb3_vds"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
