"""What each benchmark grid is for, as data: :mod:`benchmarks.report` writes a grid's paragraph from it and from the
grid's runs (their envs, seeds, budgets, the runs it shares with other grids, the sb3_vds versions that trained them).

A description says what the grid asks and what qualifies its results; it names no commit and no version: which code
trained a run is in the run's ``summary.json`` (``sb3_vds_version``), and what a version's training lacked is said once,
in :data:`VERSION_NOTES`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GridDescription:
    """What a grid is for.

    :param question: what the grid compares or measures, in one sentence
    :param conditions: how its runs are trained or judged beyond their method names (settings, success definitions)
    :param caveats: what its results do not say
    """

    question: str
    conditions: tuple[str, ...] = ()
    caveats: tuple[str, ...] = ()


#: How the runs of each series trained VDS's value ensemble (``Run.series``; ``""``: before series were kept).
SERIES_NOTES: dict[str, str] = {
    "": "VDS's ensemble targets moved by tau 0.05 after every ensemble update, its members started with PyTorch's "
    "initialisation and its inputs went through the policy's normaliser",
    "0.6": "VDS's ensemble trained as its authors' code trains it: targets by Polyak 0.95 once per training cycle, "
    "Xavier-initialised members, the ensemble's own normaliser",
}

#: What the training of runs that finished with an sb3_vds version lacked, against later versions (by the
#: ``sb3_vds_version`` of their summaries). Versions that train as their successors do have no entry.
VERSION_NOTES: dict[str, str] = {
    "0.4.1": "VDS's goals came one cycle late (chosen before the cycle's training)",
    "0.5.0": "goals were chosen at SB3's auto-reset, evaluations ran before their cycle's training, Adam was "
    "the single-tensor loop",
}

DESCRIPTIONS: dict[str, GridDescription] = {
    "baseline-mazeb": GridDescription(
        "Which agent configuration is the fair HER baseline: plain SB3 (`[sb3]`), the original HER's settings "
        "(`[original-her]`, its targets moving once per cycle) or its stabilisers with tau 0.05 per gradient step "
        "(SB3's convention; no bracket, the default configuration of every other grid).",
    ),
    "baseline-fetchpush": GridDescription(
        "The same choice of baseline configuration on FetchPush, seed by seed: it decides main-fetchpush's settings.",
    ),
    "ensemble-defaults-mazeb-per-update": GridDescription(
        "How much ensemble VDS needs on MazeB, under the per-update target schedule: 2 x 64 members at 256 per "
        "member trained every fourth (`[updates-per-step=0.25]`), every second (no bracket) and every policy step "
        "(`[updates-per-step=1]`), and critic-sized 3 x 256 members at one update per policy step.",
        caveats=("Its seeds chose VDSCallback's defaults of that series: comparisons of those defaults on them favour them.",),
    ),
    "main-mazes": GridDescription("HER against HER+VDS on the three mazes of the paper (Figure 3)."),
    "main-fetchreach": GridDescription(
        "HER against HER+VDS on FetchReach, evaluated every 500 steps to show how fast both solve it.",
    ),
    "main-fetchpush": GridDescription(
        "HER against HER+VDS on FetchPush to 1M steps.",
        conditions=("Its HER runs are baseline-fetchpush's, continued from 500k steps (their buffers grown to 1M).",),
    ),
    "sac-mazeb": GridDescription("HER against HER+VDS with SAC, the paper's other algorithm (Appendix D), on MazeB."),
    "ablation-f-disagreement": GridDescription(
        "The map f from the members' disagreement to a goal's weight (Section 3.2): std (default), var, tanh, exp.",
    ),
    "ablation-k-ensemble": GridDescription(
        "How many members the ensemble needs: K = 2, 3 (default), 5, 8.",
        conditions=("K = 2 and 3 also on seeds 3-4, which took no part in choosing the defaults.",),
    ),
    "ablation-her-vds": GridDescription(
        "Whether VDS helps without hindsight relabelling, and HER without VDS: the four combinations of both.",
    ),
    "paper-ensemble-mazeb": GridDescription(
        "The paper's ensemble (3 x 256 members, 1000 per member, one update per policy update) against "
        "VDSCallback's defaults and plain HER.",
    ),
    "hand-short": GridDescription(
        "That every Hand task trains with VDS, and what VDS costs there.",
        caveats=(
            "The paper trained these tasks for millions of steps (grid `hand-paper`, for a Ray cluster): success "
            "near 0 at this budget says nothing about either method.",
        ),
    ),
    "hand-paper": GridDescription("HER against HER+VDS on the Hand tasks at the paper's budget, for a Ray cluster."),
    "navigation-sizes": GridDescription(
        "The largest of gymnasium-robotics' PointMazes that DDPG+HER brings to 0.5 success: the navigation task.",
        conditions=(
            "The registered ids are continuing tasks whose goal stays for the whole episode "
            "(`continuing_task=True, reset_target=False`): an evaluation episode succeeds when the ball is within "
            "0.45 of the goal at its last step (`info['success']`), i.e. it reached the goal and stayed there.",
            "Evaluation goals and starts are the env's own.",
        ),
    ),
    "navigation": GridDescription(
        "HER against HER+VDS on the navigation task chosen by navigation-sizes, success as defined there; and one "
        "AntMaze_UMaze seed of each, to show that it runs and what it costs, not to compare.",
        caveats=(
            "Its wall-clock ratios are from runs that shared the machine unevenly (two to four processes on two cores).",
        ),
    ),
    "curricula-mazes": GridDescription(
        "The four curricula of `--curriculum` (uniform goals, i.e. plain HER; VDS; MEGA; OMEGA) with the same "
        "DDPG+HER agent in its default configuration, on the env's own evaluation goals.",
        conditions=(
            "MazeB's seeds 10-14 took no part in any choice of defaults.",
            "Runs of one method may come from several versions that train it bit for bit alike "
            "(tests/test_background_updates.py checks the background ensemble updates against the sequential ones).",
        ),
    ),
    "curricula-navigation": GridDescription("The four curricula on the navigation task, success as in `navigation`."),
    "curricula-fetchpush": GridDescription(
        "The four curricula on FetchPush for the budget DDPG+HER needs to pass 0.9 success (the mean over "
        "main-fetchpush's seeds).",
        caveats=(
            "FetchPush declares an unbounded goal space and these runs used no goal filter, so MEGA's and OMEGA's "
            "achieved goals were not filtered (a block pushed off the table could be a goal below it).",
        ),
    ),
    "actor-precision-mazeb": GridDescription(
        "The ensemble's actor passes (its TD targets' next actions, the candidates' actions) in bfloat16 "
        '(`[actor-precision=bfloat16]`, what `actor_precision="auto"` chooses on CPUs with AMX or AVX512-BF16) '
        "against float32, on curricula-mazes' held-out MazeB seeds.",
    ),
    "ensemble-defaults-mazeb": GridDescription(
        "VDSCallback's defaults chosen again with the ensemble trained as the authors' code trains it: 2 x 64 "
        "members at 256 per member trained every fourth, every second (no bracket) and every policy step, and the "
        "authors' maze ensemble, against HER.",
        caveats=(
            "Its verdicts choose the defaults; the comparisons of authors-default-mazes judge them on seeds that "
            "took no part.",
        ),
    ),
    "authors-regime-mazes": GridDescription(
        "The paper's comparison in the paper's regime: the original HER's exact settings in every arm "
        "(`--config original-her`, the policy's targets too moving once per cycle), HER against VDS with the "
        "authors' maze ensemble and against OMEGA.",
    ),
    "authors-default-mazes": GridDescription(
        "The same comparison in the default configuration: HER against VDS with the authors' maze ensemble and "
        "with VDSCallback's defaults, on the same mazes and seeds.",
    ),
    "authors-fetchpush": GridDescription(
        "The paper's FetchPush comparison, to the budget where DDPG+HER passes 0.9 on average: HER against VDS "
        "with the authors' maze-sized ensemble.",
        conditions=(
            "The authors' Fetch ensemble (1000 transitions per member, 100 updates per 40-update cycle) costs too "
            "much wall-clock for a run at this budget here (authors-fetch-ensemble-fetchpush gives its cost): it "
            "runs to a shorter budget there, and the maze-sized ensemble runs here.",
        ),
    ),
    "authors-fetch-ensemble-fetchpush": GridDescription(
        "VDS with the authors' own Fetch ensemble on FetchPush against HER, to a shorter budget: at its measured "
        "cost one run to this budget takes 3.6-4 hours of one core here, and a run to where HER passes 0.9 "
        "(about 700k steps) would take 13-14 hours. Each run resumes from its last checkpoint (every 10k steps) on "
        "the next call on the same disk.",
        caveats=(
            "At this budget HER is far from its 0.9: the comparison says whether the ensemble helps early, not "
            "where HER levels off.",
        ),
    ),
    "member-precision-mazeb": GridDescription(
        "Whether the value ensemble's members may train in bfloat16 (`[member-precision=bfloat16]`: the hidden "
        "layers of its training passes under autocast; weights, Adam, the output layer and the scoring of candidates "
        "in float32) without a learning difference: VDS with the authors' maze ensemble, float32 against bfloat16 "
        "members, on MazeB's held-out seeds.",
        conditions=(
            "The actor's passes for the ensemble are bfloat16 in both arms (`actor-precision=bfloat16`, what "
            '`actor_precision="auto"` chooses on CPUs with bfloat16 instructions, the CPUs where bfloat16 members '
            "save time).",
        ),
    ),
    "parking-sac-budget": GridDescription(
        "Where HER's success levels off on highway-env's parking-v0, trained as SB3's HER example trains it: one "
        "HER run to 100k steps, the most parking-sac may take, whose first part parking-sac reads.",
        conditions=(
            "SAC with the example's settings (`--config sb3-her-example`), a 100-step time limit, no target clip "
            "(dense rewards).",
        ),
    ),
    "parking-sac": GridDescription(
        "highway-env's parking-v0 as SB3's HER example trains it: HER against VDS and against OMEGA, to the "
        "budget where HER's success levels off (parking-sac-budget).",
        conditions=(
            "SAC with the example's settings (`--config sb3-her-example`), a 100-step time limit, no target clip "
            "(dense rewards).",
            "OMEGA's cutoff is stated in parking's reward scale (`--step-reward -0.5`).",
        ),
    ),
}
