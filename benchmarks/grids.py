"""Benchmark grids: which (env, method, seed) runs each comparison of the paper needs (what each is for:
:mod:`benchmarks.descriptions`).

A run is a set of ``python -m sb3_vds.train`` arguments; its method is a :class:`sb3_vds.tools.naming.Method`,
named by :func:`sb3_vds.tools.naming.format_method` exactly as the CLI names it (``ddpg+her``, ``ddpg+her+vds``,
``sac+her+vds``, ``ddpg+vds``, ``ddpg``, with the settings that differ from the defaults in brackets:
``ddpg+her+vds[disagreement=tanh]``, ``ddpg+her+vds[ensemble-size=5]``, ``ddpg+her[original-her]``, ``ddpg+her[sb3]``).

The runs without a bracket use the default configuration, the fair baseline chosen by ``baseline-mazeb``:
the original HER's stabilisers with a per-step Polyak ``tau = 0.05`` (SB3's convention) instead of the original's
once-per-cycle 0.95 (``[original-her]``), which learned several times slower on MazeB; plain SB3 (``[sb3]``)
failed outright on one of five seeds. See ``RESULTS.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sb3_vds.her.presets import CURRICULA, ENV_DEFAULTS
from sb3_vds.tools.naming import Method, format_method


@dataclass(frozen=True)
class Run:
    """One training run of a grid.

    :param env: the env id
    :param algo: the algorithm
    :param her: hindsight relabelling
    :param curriculum: the goal curriculum (``sb3_vds.her.presets.CURRICULA``: uniform goals is plain HER)
    :param seed: the seed
    :param timesteps: the budget
    :param eval_freq: env steps between evaluations
    :param eval_episodes: episodes per evaluation
    :param config: the agent's configuration (``sb3_vds.her.presets.CONFIGS``)
    :param ensemble_preset: the ensemble's preset (``sb3_vds.her.presets.ENSEMBLE_PRESETS``)
    :param ensemble: ensemble settings, as ``(VDSCallback argument, value)`` pairs
    :param extra_args: further ``python -m sb3_vds.train`` options, appended to the command (the tests' tiny budgets)
    :param mega: MEGA/OMEGA's settings, as ``(MEGACallback argument, value)`` pairs
    :param clip_return: clipped TD targets (False: ``--clip-return false``, dense rewards)
    :param series: the code version a run's results belong to (``"0.6"``: the ensemble's targets once per cycle);
        runs of different series never share results, since a method name means what its version's defaults say
    """

    env: str
    algo: str = "ddpg"
    her: bool = True
    curriculum: str = "uniform"
    seed: int = 0
    timesteps: int = 100_000
    eval_freq: int = 5_000
    eval_episodes: int = 100
    config: str = "default"
    ensemble_preset: str = "default"
    ensemble: tuple[tuple[str, Any], ...] = field(default_factory=tuple)
    extra_args: tuple[str, ...] = field(default_factory=tuple)
    series: str = ""
    mega: tuple[tuple[str, Any], ...] = field(default_factory=tuple)
    clip_return: bool = True

    @property
    def spec(self) -> Method:
        """What the run trains."""
        return Method(
            algo=self.algo,
            her=self.her,
            curriculum=self.curriculum,
            config=self.config,
            ensemble_preset=self.ensemble_preset,
            ensemble=self.ensemble,
            mega=self.mega,
            clip_return=self.clip_return,
        )

    @property
    def method(self) -> str:
        """The method's name, as the CLI names it, e.g. ``ddpg+her+vds[ensemble-size=5]``."""
        return format_method(self.spec)

    @property
    def key(self) -> str:
        """Directory of the run inside its grid: ``<env>/<method>/s<seed>``, under ``v<series>/`` for a series."""
        key = f"{self.env}/{self.method}/s{self.seed}"
        return f"v{self.series}/{key}" if self.series else key

    def train_args(self, log_dir: str) -> list[str]:
        """Arguments of ``python -m sb3_vds.train`` for this run."""
        return [
            "--env", self.env, *self.spec.cli_args(),
            "--seed", str(self.seed), "--timesteps", str(self.timesteps), "--eval-freq", str(self.eval_freq),
            "--eval-episodes", str(self.eval_episodes), "--log-dir", log_dir,
            # The buffer never wraps within these budgets, so a budget-sized buffer trains identically to
            # the paper's 1e6 and keeps checkpoints small.
            "--buffer-size", str(min(1_000_000, self.timesteps)), "--resume", "--no-progress-bar", *self.extra_args,
        ]  # fmt: skip


def _pair(env: str, seeds: range, timesteps: int, eval_freq: int = 5_000, algo: str = "ddpg", **kw: object) -> list[Run]:
    """HER vs HER+VDS for every seed."""
    return [
        Run(env, algo=algo, curriculum=curriculum, seed=seed, timesteps=timesteps, eval_freq=eval_freq, **kw)  # type: ignore[arg-type]
        for seed in seeds
        for curriculum in ("uniform", "vds")
    ]


def _ensemble(hidden: tuple[int, ...], updates_per_step: float, batch: int = 256) -> tuple[tuple[str, Any], ...]:
    """An ensemble's members, batch per member and updates per policy step."""
    return (("hidden_sizes", hidden), ("batch_size", batch), ("updates_per_step", updates_per_step))


MAZES = tuple(env_id for env_id in ENV_DEFAULTS if env_id.startswith("Maze"))
FETCH_TASKS = tuple(env_id for env_id in ENV_DEFAULTS if env_id.startswith("Fetch"))
HAND_TASKS = tuple(env_id for env_id in ENV_DEFAULTS if env_id.startswith("Hand"))

GRIDS: dict[str, list[Run]] = {
    # Plain SB3 ([sb3]: its own tau 0.05), the original HER's preset as it is ([original-her]: the stabilisers
    # and the original's slow target schedule), and the stabilisers with tau 0.05 (no bracket: the default
    # configuration, the baseline of every other grid).
    "baseline-mazeb": [
        Run("MazeB-v0", seed=seed, config=config) for seed in range(5) for config in ("sb3", "original-her", "default")
    ],
    # About 65-95 min per run here, two at a time (the report's table has each). Seed by seed, all three
    # configurations: which of the baseline and [paper] is stronger on FetchPush decides main-fetchpush's
    # settings, so every seed compares them.
    "baseline-fetchpush": [
        Run("FetchPush-v4", seed=seed, timesteps=500_000, eval_freq=10_000, config=config)
        for seed in range(3)
        for config in ("default", "sb3", "original-her")
    ],
    "main-mazes": [run for maze in MAZES for run in _pair(maze, range(5), 100_000)],
    # FetchReach is solved within 2k steps by both: evaluations every 500 steps show how fast.
    "main-fetchreach": _pair("FetchReach-v4", range(5), 20_000, eval_freq=500),
    # Its HER runs are baseline-fetchpush's ddpg+her runs (same key) continued from 500k to 1M: the runner
    # resumes their checkpoints and grows their buffers (budget-sized) to 1M.
    "main-fetchpush": _pair("FetchPush-v4", range(3), 1_000_000, eval_freq=10_000),
    # One training env, the paper's SAC setting (Appendix D) and the CLI's default for --algo sac.
    "sac-mazeb": _pair("MazeB-v0", range(3), 100_000, algo="sac"),
    # The defaults (f=std, K=3) and f=uniform (plain HER) are the main grid's runs, shared, not rerun.
    "ablation-f-disagreement": [
        Run("MazeB-v0", curriculum=curriculum, seed=seed, ensemble=ensemble)
        for seed in range(3)
        for curriculum, ensemble in (
            ("uniform", ()),
            ("vds", ()),
            *(("vds", (("disagreement", f),)) for f in ("var", "tanh", "exp")),
        )
    ],
    "ablation-k-ensemble": [
        Run("MazeB-v0", curriculum="vds", seed=seed, ensemble=(("ensemble_size", k),))
        for seed in range(3)
        for k in (2, 3, 5, 8)
    ]
    # K=2 was ahead of the default K=3 on seeds 0-2, the seeds that chose the defaults: seeds 3-4 (K=3's are
    # main-mazes runs, shared) say whether that holds on seeds that took no part in any choice.
    + [Run("MazeB-v0", curriculum="vds", seed=seed, ensemble=(("ensemble_size", 2),)) for seed in (3, 4)]
    + [Run("MazeB-v0", curriculum="vds", seed=seed) for seed in (3, 4)],
    "ablation-her-vds": [
        Run(env, her=her, curriculum=curriculum, seed=seed, timesteps=steps, eval_freq=freq)
        for env, steps, freq in (("MazeB-v0", 100_000, 5_000), ("FetchReach-v4", 20_000, 500))
        for seed in range(3)
        for her in (False, True)
        for curriculum in ("uniform", "vds")
    ],
    # The paper's ensemble (3 x 256, 1000 per member, one update per policy update) against the defaults and
    # plain HER on the same seeds; the latter two are main-mazes runs, shared.
    "paper-ensemble-mazeb": [
        run
        for seed in range(3)
        for run in (
            *_pair("MazeB-v0", range(seed, seed + 1), 100_000),
            Run("MazeB-v0", curriculum="vds", seed=seed, ensemble_preset="paper"),
        )
    ],
    "ensemble-defaults-mazeb-per-update": [
        Run("MazeB-v0", curriculum=curriculum, seed=seed, ensemble=ensemble)
        for seed in range(3)
        for curriculum, ensemble in (
            ("uniform", ()),
            ("vds", _ensemble((64, 64), 0.25)),
            ("vds", ()),
            ("vds", _ensemble((64, 64), 1.0)),
            ("vds", _ensemble((256, 256, 256), 1.0)),
        )
    ],
    # Short budgets here; the paper's millions of steps are for machines with more cores (--ray-address).
    "hand-short": [run for task in HAND_TASKS for run in _pair(task, range(1), 50_000, eval_freq=10_000, eval_episodes=20)],
    "hand-paper": [run for task in HAND_TASKS for run in _pair(task, range(5), 2_000_000, eval_freq=20_000)],
    # gymnasium-robotics' PointMaze (registered ids: continuing, the goal kept all episode; success is being
    # within 0.45 of the goal at the episode's last step). DDPG+HER alone, seed 0, on Medium and Large: the
    # largest one it brings to 0.5 within the budget is the navigation task (UMaze, smaller, was not needed).
    "navigation-sizes": [
        Run(maze, seed=0, timesteps=1_000_000, eval_freq=20_000) for maze in ("PointMaze_Medium-v3", "PointMaze_Large-v3")
    ],
    # The navigation task chosen by navigation-sizes, HER against HER+VDS (its seed-0 HER run shared), and one
    # AntMaze_UMaze seed of each to show it runs and what it costs.
    "navigation": _pair("PointMaze_Medium-v3", range(3), 1_000_000, eval_freq=20_000)
    + _pair("AntMaze_UMaze-v5", range(1), 100_000, eval_freq=20_000, eval_episodes=50),
    # Seed by seed, so that an interrupted grid leaves whole seeds.
    "curricula-mazes": [
        Run(maze, curriculum=curriculum, seed=seed)
        for maze, seeds in (("MazeB-v0", range(10, 15)), ("MazeC-v0", range(5)))
        for seed in seeds
        for curriculum in CURRICULA
    ],
    "curricula-navigation": [
        Run("PointMaze_Medium-v3", curriculum=curriculum, seed=seed, timesteps=1_000_000, eval_freq=20_000)
        for seed in range(3)
        for curriculum in CURRICULA
    ],
    # 700k: the budget DDPG+HER needs to pass 0.9 (663k, the mean of main-fetchpush's 3 seeds), rounded up.
    "curricula-fetchpush": [
        Run("FetchPush-v4", curriculum=curriculum, seed=seed, timesteps=700_000, eval_freq=10_000)
        for seed in range(3)
        for curriculum in CURRICULA
    ],
    "actor-precision-mazeb": [
        Run("MazeB-v0", curriculum=curriculum, seed=seed, ensemble=ensemble)
        for seed in range(10, 15)
        for curriculum, ensemble in (("uniform", ()), ("vds", ()), ("vds", (("actor_precision", "bfloat16"),)))
    ],
}


#: The code version of the grids that train VDS's ensemble as its authors did (targets once per cycle).
SERIES = "0.6"
MAZE_SEEDS = (("MazeA-v0", range(5)), ("MazeB-v0", range(10, 15)), ("MazeC-v0", range(5)))
#: The ensembles that compete for VDSCallback's defaults on MazeB s0-2.
DEFAULT_CANDIDATES: tuple[tuple[tuple[str, Any], ...], ...] = (
    _ensemble((64, 64), 0.25),
    _ensemble((64, 64), 0.5),
    _ensemble((64, 64), 1.0),
)

GRIDS.update(
    {
        # VDSCallback's defaults chosen again, the ensemble's targets moving once per cycle: 2 x 64 members at 256 per
        # member, trained every fourth, every second and every policy step, against the authors' maze ensemble and HER.
        "ensemble-defaults-mazeb": [
            Run("MazeB-v0", curriculum=curriculum, seed=seed, ensemble=ensemble, ensemble_preset=preset, series=SERIES)
            for seed in range(3)
            for curriculum, preset, ensemble in (
                ("uniform", "default", ()),
                *(("vds", "default", candidate) for candidate in DEFAULT_CANDIDATES),
                ("vds", "authors-maze", ()),
            )
        ],
        # The paper's comparison in the paper's regime: the original HER's exact settings in both arms (its targets
        # too move once per cycle), VDS with the authors' maze ensemble, and OMEGA, on seeds that chose nothing.
        "authors-regime-mazes": [
            Run(maze, curriculum=curriculum, seed=seed, config="original-her", ensemble_preset=preset, series=SERIES)
            for maze, seeds in MAZE_SEEDS
            for seed in seeds
            for curriculum, preset in (("uniform", "default"), ("vds", "authors-maze"), ("omega", "default"))
        ],
        # The same in the default configuration (the policy's tau 0.05 per gradient step): HER, the authors' maze
        # ensemble and VDSCallback's defaults.
        "authors-default-mazes": [
            Run(maze, curriculum=curriculum, seed=seed, ensemble_preset=preset, series=SERIES)
            for maze, seeds in MAZE_SEEDS
            for seed in seeds
            for curriculum, preset in (("uniform", "default"), ("vds", "authors-maze"), ("vds", "default"))
        ],
    }
)

#: FetchPush's budget for the paper's comparison: where DDPG+HER passes 0.9 on average. 700k was curricula-fetchpush's
#: (its HER seeds passed 0.9 at 663k on average), but this grid's HER seeds printed 0.45, 0.91 and 0.79 at 700k (two
#: of three still climbing), so the grid's runs go on to 1M (SB3's default replay buffer), continued from their
#: 700k checkpoints.
FETCHPUSH_STEPS = 1_000_000
#: The budget of VDS with the authors' Fetch ensemble on FetchPush. Its ensemble does 100 updates of 3 x 1000
#: transitions per 40-update cycle: ``benchmarks.cost`` (10k steps, cost.csv) puts it at 6.4x HER's wall-clock, so a
#: run to 700k (where HER passes 0.9) would take 13-14 hours of one core, past the 8 hours a run may take here; 150k
#: takes 3.6-4 hours (91-96 s per 1k steps measured beside another run) and resumes from its checkpoints. HER's
#: success is still at its floor there (0.07-0.10), so this grid measures early learning and cost only.
AUTHORS_FETCH_STEPS = 150_000


def _fetchpush_twins(timesteps: int, preset: str) -> list[Run]:
    """HER and VDS with the ensemble ``preset`` on FetchPush s0-2 (series 0.6), evaluated every 10k steps."""
    return [
        Run("FetchPush-v4", curriculum=curriculum, seed=seed, timesteps=timesteps, eval_freq=10_000,
            ensemble_preset=ensemble, series=SERIES)
        for seed in range(3)
        for curriculum, ensemble in (("uniform", "default"), ("vds", preset))
    ]  # fmt: skip


GRIDS.update(
    {
        # The paper's FetchPush comparison: HER against VDS with the authors' maze-sized ensemble (3 x 256, 256 per
        # member, one update per policy update; its cost is in cost.csv), to the budget where HER passes 0.9. Run the
        # HER runs two at a time (--match '*/ddpg+her/*') and the VDS runs with --jobs 1, where the ensemble's worker
        # takes the second core: about 11-13 s per 1k steps there (s0's first 240k), about 3-3.5 h a 1M VDS run.
        "authors-fetchpush": _fetchpush_twins(FETCHPUSH_STEPS, "authors-maze"),
        # The authors' own Fetch ensemble against the first part of the same HER runs (read at this budget).
        "authors-fetch-ensemble-fetchpush": _fetchpush_twins(AUTHORS_FETCH_STEPS, "authors-fetch"),
    }
)

#: The ensemble's passes in bfloat16: the actor's (``actor_precision="auto"`` on CPUs with bfloat16 instructions) in
#: both arms, the members' training passes in one. With the authors' Fetch sizes a training cycle takes 1.9x less
#: time with bfloat16 members (the actor's in float32) and 2.6x less with both, on an AMD EPYC with AVX512-BF16.
BFLOAT16_ACTOR = (("actor_precision", "bfloat16"),)

GRIDS.update(
    {
        # Whether the members may train in bfloat16: the authors' maze ensemble (the smallest of their sizes, where
        # bfloat16 saves least) with float32 and bfloat16 members, on MazeB's held-out seeds, HER shared.
        "member-precision-mazeb": [
            Run("MazeB-v0", curriculum=curriculum, seed=seed, ensemble_preset=preset, ensemble=ensemble, series=SERIES)
            for seed in range(10, 15)
            for curriculum, preset, ensemble in (
                ("uniform", "default", ()),
                ("vds", "authors-maze", BFLOAT16_ACTOR),
                ("vds", "authors-maze", (*BFLOAT16_ACTOR, ("member_precision", "bfloat16"))),
            )
        ],
    }
)

#: highway-env's parking-v0 as SB3's HER example trains it (SAC, its settings), with a 100-step time limit (the RL
#: Zoo's) and no target clip (dense rewards); OMEGA's cutoff in parking's reward scale.
PARKING_ARGS = ("--gym-packages", "highway_env", "--max-episode-steps", "100")
PARKING_STEP_REWARD = -0.5
#: Where HER's success levels off on parking-v0, measured on one HER run first (parking-sac-budget: s0 to 100k, 20
#: evaluation episodes every 5k): 0.45 at 15k, 0.9 at 35k, then 0.9-1.0 at every evaluation from 35k to 95k (0.7 at
#: 100k). 60k leaves a margin for slower seeds.
PARKING_STEPS = 60_000


def _parking(curriculum: str, seed: int, timesteps: int, mega: tuple[tuple[str, Any], ...] = ()) -> Run:
    """A parking-v0 run as SB3's HER example trains it (see :data:`PARKING_ARGS`)."""
    return Run(
        "parking-v0",
        algo="sac",
        curriculum=curriculum,
        seed=seed,
        timesteps=timesteps,
        config="sb3-her-example",
        clip_return=False,
        # An evaluation episode is 100 steps of a slow env: 20 of them every 5k steps.
        eval_episodes=20,
        mega=mega,
        extra_args=PARKING_ARGS,
        series=SERIES,
    )


GRIDS.update(
    {
        # One HER run to the most, to find where HER's success levels off (parking-sac reads its first part).
        "parking-sac-budget": [_parking("uniform", 0, 100_000)],
        "parking-sac": [
            _parking(curriculum, seed, PARKING_STEPS, mega)
            for seed in range(3)
            for curriculum, mega in (("uniform", ()), ("vds", ()), ("omega", (("step_reward", PARKING_STEP_REWARD),)))
        ],
    }
)

#: Order in which ``--grid all`` runs them on these machines (the fair baseline first).
DEFAULT_ORDER = (
    "baseline-mazeb",
    "ensemble-defaults-mazeb-per-update",
    "main-mazes",
    "main-fetchreach",
    "ablation-f-disagreement",
    "ablation-k-ensemble",
    "ablation-her-vds",
    "paper-ensemble-mazeb",
    "sac-mazeb",
    "hand-short",
    "baseline-fetchpush",
    "main-fetchpush",
    "navigation-sizes",
    "navigation",
    "curricula-mazes",
    "curricula-navigation",
    "curricula-fetchpush",
    "actor-precision-mazeb",
    "ensemble-defaults-mazeb",
    "authors-regime-mazes",
    "authors-default-mazes",
    "authors-fetchpush",
    "authors-fetch-ensemble-fetchpush",
    "member-precision-mazeb",
    "parking-sac-budget",
    "parking-sac",
)
