"""Generate ``benchmarks/RESULTS.md`` and its plots from the committed result files.

    python -m benchmarks.report

Every number comes from ``benchmarks/results/`` (``runs/<env>/<method>/s<seed>/{evaluations.csv,
summary.json}`` and ``cost.csv``); each table names the command that produced its runs.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import platform
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from importlib import metadata
from typing import NamedTuple

import numpy as np
from packaging.version import Version

from benchmarks.descriptions import DESCRIPTIONS, SERIES_NOTES, VERSION_NOTES
from benchmarks.grids import DEFAULT_ORDER, GRIDS, Run
from benchmarks.run_grid import RESULTS_DIR, command_threads, is_finished, measured_cost, read_evaluations, result_dir
from sb3_vds import __version__
from sb3_vds.her.presets import CURRICULA
from sb3_vds.tools.naming import format_method, her_twin, parse_method
from sb3_vds.tools.plot import bootstrap_interval, plot_runs
from sb3_vds.tools.run_dir import RENAMED_SUMMARY_KEYS, atomic_write, rename_counters

HERE = os.path.dirname(os.path.abspath(__file__))

PLOTS_DIR = os.path.join(HERE, "plots")
THRESHOLDS = (0.5, 0.9)
#: Every interval draws from a fresh generator of this seed: a figure depends on its own values only, so a
#: finished grid's figures stay the same when other runs are added to the report.
BOOTSTRAP_SEED = 0
#: Fewest paired seeds for a verdict of "ahead" or "no clear difference".
MIN_VERDICT_SEEDS = 3
#: One seed's evaluation noise: its mean success over >= 20 evaluations of 100 episodes has a standard error
#: of about 0.01 (binomial std <= 0.05 per evaluation).
SEED_NOISE = 0.01
#: Smallest mean difference called "ahead": twice one seed's evaluation noise, so less is within it.
MIN_EFFECT = 2 * SEED_NOISE
#: Smallest difference of the unreachable share called "fewer" or "more": twice one seed's noise in it, the binomial
#: standard error of a share near 0.25 over the ~2000 goals a 100k-step run chooses (about 0.01).
MIN_SHARE_EFFECT = 0.02
#: Runs that chose VDSCallback's ensemble defaults (ensemble-defaults-mazeb): (env, method) -> seeds. Comparisons
#: on them favour the defaults, so a verdict that uses them says so and gives the other seeds' difference alone.
SELECTION_SEEDS: dict[tuple[str, str], tuple[int, ...]] = {("MazeB-v0", "ddpg+her+vds"): (0, 1, 2)}


def _paired_seeds(count: int) -> str:
    return f"{count} paired seed{'s' * (count != 1)}"


def _seed_names(seeds: Iterable[int]) -> str:
    return ", ".join(f"s{seed}" for seed in seeds)


def core_seconds(summary: dict) -> tuple[float, float]:
    """Training and evaluation core-seconds of a finished run: its wall-clock times the cores it held."""
    cores = command_threads(summary)
    return summary["wall_seconds"] * cores, summary.get("eval_seconds", 0.0) * cores


def _ratio_cell(ratio: float) -> str:
    return "n/a" if np.isnan(ratio) else f"{ratio:.2f}x"


def load(run: Run, results_dir: str = RESULTS_DIR) -> tuple[np.ndarray, np.ndarray, dict]:
    """Steps, success rates and summary of a finished run, up to the run's budget.

    For a run trained past this grid's budget (see :func:`~benchmarks.run_grid.read_evaluations`), the
    summary's training wall-clock is the evaluation row's at the budget, and its evaluation seconds are
    scaled to the share of its steps up to the budget.
    """
    directory = result_dir(run, results_dir)
    with open(os.path.join(directory, "summary.json")) as file:
        summary = rename_counters(json.load(file), RENAMED_SUMMARY_KEYS)
    rows = read_evaluations(run, results_dir)
    if summary["timesteps"] > run.timesteps:
        share = run.timesteps / summary["timesteps"]
        summary = {
            **summary,
            "timesteps": run.timesteps,
            "wall_seconds": float(rows[-1]["wall_seconds"]),
            # Evaluations are evenly spaced (every eval_freq steps), and goals are chosen at every episode start
            # and the curriculum trains every rollout: their time scales with the steps.
            **{key: summary[key] * share for key in ("eval_seconds", *CURRICULUM_COUNTERS) if key in summary},
        }
        # The command that trained it up to this budget, when the run was published at it before.
        produced = [c["command"] for c in summary.get("earlier_commands", []) if c["timesteps"] >= run.timesteps]
        if produced:
            summary["command"] = produced[0]
    steps = np.array([int(row["timesteps"]) for row in rows])
    success = np.array([float(row["success_rate"]) for row in rows])
    return steps, success, summary


#: The summary's seconds of the curriculum: its own training, then the three parts of choosing goals.
CURRICULUM_COUNTERS = (
    "curriculum_update_seconds",
    "curriculum_candidates_seconds",
    "curriculum_scoring_seconds",
    "curriculum_set_goal_seconds",
)


def goal_choice_seconds(curriculum: str, update: float, candidates: float, scoring: float, set_goal: float) -> float:
    """Seconds spent choosing goals: drawing candidates, scoring them, setting the goals, and for MEGA and OMEGA
    their own training (the density's and alpha's fits, only ever used to choose goals; VDS's ensemble updates
    are its training cost, reported apart)."""
    return candidates + scoring + set_goal + (update if curriculum in ("mega", "omega") else 0.0)


def goal_choice_share(summary: dict) -> float | None:
    """Goal choice's share of a run's training wall-clock (None: a summary of sb3_vds < 0.3 without timings)."""
    if not all(key in summary for key in CURRICULUM_COUNTERS):
        return None
    curriculum = parse_method(summary["method"]).curriculum
    seconds = goal_choice_seconds(curriculum, *(float(summary[key]) for key in CURRICULUM_COUNTERS))
    return seconds / float(summary["wall_seconds"])


def steps_to(steps: np.ndarray, success: np.ndarray, threshold: float) -> float | None:
    """First evaluation step with success >= threshold (None: not reached)."""
    reached = np.flatnonzero(success >= threshold)
    return float(steps[reached[0]]) if len(reached) else None


def fmt_interval(values: Sequence[float], digits: int = 2, scale: float = 1.0) -> str:
    """``mean [low, high]`` with a 95% bootstrap interval over seeds."""
    array = np.asarray(values, dtype=float) / scale
    low, high = bootstrap_interval(array, np.random.default_rng(BOOTSTRAP_SEED))
    if len(array) == 1:
        return f"{array[0]:.{digits}f}"
    return f"{array.mean():.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def method_table(env: str, runs: list[Run], results_dir: str = RESULTS_DIR) -> tuple[list[str], dict[str, dict]]:
    """Markdown rows per method of one env, and per-method data for verdicts."""
    by_method: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        if is_finished(run, results_dir):
            by_method[run.method].append(run)
    lines = [
        "| method | seeds | steps to 0.5 | steps to 0.9 | success at budget | mean success over evaluations "
        "| wall-clock per run (min) |",
        "|---|---|---|---|---|---|---|",
    ]
    data: dict[str, dict] = {}
    for method, method_runs in sorted(by_method.items()):
        curves = [load(run, results_dir) for run in method_runs]
        cells = []
        for threshold in THRESHOLDS:
            reached = [steps_to(steps, success, threshold) for steps, success, _ in curves]
            hits = [value for value in reached if value is not None]
            if len(hits) < len(reached):
                cells.append(
                    f"not reached by {len(reached) - len(hits)}/{len(reached)} seeds"
                    + (f"; others {fmt_interval(hits, 0, 1000)}k" if hits else "")
                )
            else:
                cells.append(f"{fmt_interval(hits, 1, 1000)}k")
        final = [success[-1] for _, success, _ in curves]
        area = [success.mean() for _, success, _ in curves]
        # Wall-clock figures compare only the runs that had one core each (see command_threads).
        wall: dict[int, float] = {}
        alone = []
        for run, (_, _, summary) in zip(method_runs, curves, strict=True):
            threads, minutes = command_threads(summary), summary["wall_seconds"] / 60
            if threads == 1:
                wall[run.seed] = minutes
            else:
                alone.append(f"s{run.seed} on {threads} threads: {minutes:.1f}")
        wall_cell = "; ".join(([fmt_interval(list(wall.values()), 1)] if wall else []) + alone)
        budget = max(int(steps[-1]) for steps, _, _ in curves)
        lines.append(
            f"| {method} | {len(curves)} | {cells[0]} | {cells[1]} | {fmt_interval(final)} at {budget // 1000}k | "
            f"{fmt_interval(area)} | {wall_cell} |"
        )
        data[method] = {
            "runs": method_runs,
            "area": dict(zip([r.seed for r in method_runs], area, strict=True)),
            "wall": wall,
            # Which code and machine trained each run (None where its summary predates recording it).
            "machine": {
                run.seed: (summary.get("sb3_vds_version"), summary.get("cpu"))
                for run, (_, _, summary) in zip(method_runs, curves, strict=True)
            },
            "summaries": [summary for _, _, summary in curves],
            "unreachable": {
                run.seed: summary["unreachable_goal_share"]
                for run, (_, _, summary) in zip(method_runs, curves, strict=True)
                if "unreachable_goal_share" in summary
            },
        }  # fmt: skip
    return lines, data


#: :func:`method_table` of each env of a grid, by env (the env's Markdown rows and per-method data).
Tables = dict[str, tuple[list[str], dict[str, dict]]]


def runs_by_env(runs: Sequence[Run]) -> dict[str, list[Run]]:
    """A grid's runs grouped by env, in the grid's order."""
    by_env: dict[str, list[Run]] = defaultdict(list)
    for run in runs:
        by_env[run.env].append(run)
    return dict(by_env)


def env_tables(runs: Sequence[Run], results_dir: str = RESULTS_DIR) -> Tables:
    """:func:`method_table` of each env of a grid's runs, read once for every section that shows them."""
    return {env: method_table(env, env_runs, results_dir) for env, env_runs in runs_by_env(runs).items()}


def defined_seeds(runs: Sequence[Run]) -> dict[str, set[int]]:
    """The seeds that ``runs`` (a grid's, of one env) define per method, finished or not: :func:`verdict`'s
    ``defined``."""
    seeds: dict[str, set[int]] = defaultdict(set)
    for run in runs:
        seeds[run.method].add(run.seed)
    return dict(seeds)


class Verdict(NamedTuple):
    """A paired comparison as the report prints it, and the method it puts ahead (``None``: neither)."""

    text: str
    leader: str | None
    #: The mean over paired seeds of treatment minus base.
    mean: float
    #: The verdict's first words as the text prints them (Markdown), e.g. ``**ddpg+her+vds ahead**``.
    headline: str = ""
    #: The 95% bootstrap interval of ``mean``.
    interval: tuple[float, float] = (np.nan, np.nan)
    #: The paired seeds.
    seeds: tuple[int, ...] = ()
    #: The mean of treatment's wall-clock over base's, over the paired seeds where both trained on one thread
    #: (NaN: on none).
    ratio: float = np.nan
    #: The paired seeds on which one of the methods chose the defaults (``SELECTION_SEEDS``).
    chose: tuple[int, ...] = ()


def paired_difference(data: dict[str, dict], base: str, treatment: str, field: str) -> tuple[list[int], np.ndarray]:
    """Common seeds of two methods and ``treatment - base`` of the per-seed ``field`` on them."""
    if base not in data or treatment not in data:
        return [], np.array([])
    seeds = sorted(set(data[base][field]) & set(data[treatment][field]))
    return seeds, np.array([data[treatment][field][s] - data[base][field][s] for s in seeds])


def _seed_list(seeds: Sequence[int], diff: np.ndarray) -> str:
    return ", ".join(f"s{seed} {value:+.3f}" for seed, value in zip(seeds, diff, strict=True))


def _same_machine(data: dict[str, dict], base: str, treatment: str, seed: int) -> bool:
    """Whether both twins of ``seed`` were trained by one sb3_vds version on one CPU, as far as their summaries
    record it (a summary from before a field was recorded does not rule it out)."""
    unknown = (None, None)
    base_machine = data[base].get("machine", {}).get(seed, unknown)
    treatment_machine = data[treatment].get("machine", {}).get(seed, unknown)
    return all(a is None or b is None or a == b for a, b in zip(base_machine, treatment_machine, strict=True))


def verdict(
    data: dict[str, dict],
    base: str,
    treatment: str,
    env: str | None = None,
    defined: dict[str, set[int]] | None = None,
) -> Verdict | None:
    """Paired comparison over common seeds of the mean success over evaluations.

    :param env: the env of the runs, which says whether some of them chose the defaults (``SELECTION_SEEDS``)
    :param defined: the seeds the grid defines per method, which say whether an unpaired finished run's twin
        is still to come; None: every twin is taken to be defined
    """
    seeds, diff = paired_difference(data, base, treatment, "area")
    if not seeds:
        return None
    chose = tuple(
        sorted({seed for method in (base, treatment) for seed in SELECTION_SEEDS.get((env or "", method), ())} & set(seeds))
    )
    # A seed where either run had more than one thread (command_threads), or where the twins were trained by
    # different sb3_vds versions or on different CPUs, has no comparable wall-clock ratio.
    threaded = [s for s in seeds if s not in data[treatment]["wall"] or s not in data[base]["wall"]]
    apart = [s for s in seeds if s not in threaded and not _same_machine(data, base, treatment, s)]
    timed = [s for s in seeds if s not in threaded and s not in apart]
    ratio = np.mean([data[treatment]["wall"][s] / data[base]["wall"][s] for s in timed]) if timed else np.nan
    reasons = [f"on {_seed_names(threaded)} a twin trained on more than one thread"] if threaded else []
    if apart:
        reasons.append(f"on {_seed_names(apart)} the twins were trained by other sb3_vds versions or CPUs")
    if timed:
        clock = (
            f"wall-clock ratio {ratio:.2f}x" + (f" over {_seed_names(timed)}" if reasons else "")
            + " (these runs did not always share the machine alike; the cost section measures the ratio side by "
            "side)"
        )  # fmt: skip
        if reasons:
            clock += f"; left out of it: {'; '.join(reasons)}"
    else:
        clock = f"no wall-clock ratio: {'; '.join(reasons)}"
    low, high = bootstrap_interval(diff, np.random.default_rng(BOOTSTRAP_SEED))
    paired = _paired_seeds(len(seeds))
    leader = None
    planned = len(defined.get(base, set()) & defined.get(treatment, set())) if defined is not None else None
    if planned is not None and planned < MIN_VERDICT_SEEDS:
        # hand-short's one seed shows that a task runs and what VDS costs there; it can never give a verdict.
        word = f"**{paired}: no verdict** (the grid defines {planned}; a verdict needs {MIN_VERDICT_SEEDS})"
    elif len(seeds) < MIN_VERDICT_SEEDS:
        # Two seeds' percentile interval is just the span of the two differences: no verdict below three.
        word = f"**{paired}: no verdict yet**"
    elif (low > 0 or high < 0) and abs(diff.mean()) >= MIN_EFFECT:
        leader = treatment if low > 0 else base
        word = f"**{leader} ahead**"
        # Ahead on every seed, yet on some by no more than one seed's noise: the verdict rests on the others.
        close = [f"s{seed}" for seed, value in zip(seeds, diff, strict=True) if abs(value) <= SEED_NOISE]
        if close:
            word += f" (by no more than one seed's noise, {SEED_NOISE}, on {', '.join(close)})"
    elif low > 0 or high < 0:
        word = f"**no clear difference** (every seed one way, by less than {MIN_EFFECT} on average)"
    else:
        word = "**no clear difference**"
    if planned is not None and MIN_VERDICT_SEEDS <= len(seeds) < planned:
        # Part of the grid's pairs: the figures so far, not yet its verdict (nothing follows from it).
        word = f"**interim, {len(seeds)} of {planned} paired seeds:** {word}"
        leader = None
    # A finished seed whose twin has not run yet is in the table above but not in this comparison: say so.
    waiting: list[str] = []
    twinless: list[str] = []
    for method, other in ((base, treatment), (treatment, base)):
        left = sorted(set(data[method]["area"]) - set(seeds))
        # A shared run (another grid's seed) may have no twin in this grid at all: it will never be compared here.
        coming = [seed for seed in left if defined is None or seed in defined.get(other, set())]
        never = [seed for seed in left if seed not in coming]
        waiting += [f"{method} {_seed_names(coming)}"] if coming else []
        twinless += [f"{method} {_seed_names(never)}"] if never else []
    text = (
        f"{word}: {treatment} minus {base}, mean success over evaluations, {diff.mean():+.3f} "
        f"(95% bootstrap [{low:+.3f}, {high:+.3f}], {paired}; per seed {_seed_list(seeds, diff)}); {clock}."
        + (f" Finished but not compared until their twins finish: {'; '.join(waiting)}." if waiting else "")
        + (f" Finished, with no twin in this grid: {'; '.join(twinless)}." if twinless else "")
        + _selection_note(env, (base, treatment), seeds, diff, chose)
    )
    interval = (float(low), float(high))
    return Verdict(text, leader, float(diff.mean()), word, interval, tuple(seeds), float(ratio), chose)


def _selection_note(
    env: str | None, methods: Sequence[str], seeds: Sequence[int], diff: np.ndarray, chose: Sequence[int]
) -> str:
    """Which of the compared runs chose the defaults (``chose``, of ``seeds``), and the difference on the other
    seeds alone."""
    if not chose:
        return ""
    names = " and ".join(method for method in methods if (env, method) in SELECTION_SEEDS)
    note = f" {names}'s {_seed_names(chose)} chose VDSCallback's defaults"
    held_out = [i for i, seed in enumerate(seeds) if seed not in chose]
    if not held_out:
        return note + ": every seed here is one they were chosen on."
    rest = diff[held_out]
    return note + f"; the other seeds alone: {rest.mean():+.3f} ({_seed_list([seeds[i] for i in held_out], rest)})."


def pending(data: dict[str, dict], pairs: Sequence[tuple[str, str]]) -> str | None:
    """The grid's comparisons that cannot have a verdict yet because one side has no finished run."""
    waiting = sorted({method for pair in pairs for method in pair if method not in data})
    if not waiting:
        return None
    whose = "its" if len(waiting) == 1 else "their"
    return f"**no verdict yet** for the comparisons of {', '.join(waiting)}: none of {whose} runs has finished."


def share_difference(
    data: dict[str, dict], base: str, treatment: str, defined: dict[str, set[int]] | None = None
) -> str | None:
    """Paired difference of the share of chosen training goals that are unreachable (MazeC), or None.

    :param defined: the seeds the grid defines per method (as :func:`verdict`'s): on part of them the figures are
        marked interim and claim nothing; None: every twin is taken to be defined
    """
    seeds, diff = paired_difference(data, base, treatment, "unreachable")
    if not seeds or not any(data[base]["unreachable"][s] > 0 for s in seeds):
        return None  # no unreachable goal in this env
    low, high = bootstrap_interval(diff, np.random.default_rng(BOOTSTRAP_SEED))
    paired = _paired_seeds(len(seeds))
    planned = len(defined.get(base, set()) & defined.get(treatment, set())) if defined is not None else None
    if len(seeds) < MIN_VERDICT_SEEDS:  # as the verdicts: no claim below three seeds
        said = "no verdict yet"
    elif (low > 0 or high < 0) and abs(diff.mean()) >= MIN_SHARE_EFFECT:
        said = f"{treatment} chose {'fewer' if high < 0 else 'more'} unreachable goals"
    elif low > 0 or high < 0:
        said = f"no clearly different share (every seed one way, by less than {MIN_SHARE_EFFECT} on average)"
    else:
        said = f"{treatment} chose no clearly different share of unreachable goals"
    if planned is not None and MIN_VERDICT_SEEDS <= len(seeds) < planned:
        said = f"interim, {len(seeds)} of {planned} paired seeds: {said}"
    return (
        f"Unreachable share, {treatment} minus {base}: {diff.mean():+.3f} (95% bootstrap [{low:+.3f}, "
        f"{high:+.3f}], {paired}): {said}."
    )


def baseline_choice(incumbent: str, challenger: str, users: str, compared: Verdict | None) -> str:
    """Which configuration the other grids' HER and HER+VDS runs use (issue "benchmarks", item 2: the
    stronger one), by the rule that the incumbent stays unless the challenger is ahead in ``compared``."""
    if compared is None:
        return f"**Baseline choice**: not made yet; {incumbent} and {challenger} have no paired seeds."
    if compared.leader == challenger:
        return (
            f"**Baseline choice**: {challenger} is ahead of {incumbent}, so {users} must switch to it "
            "(`BASE_ARGS` in `benchmarks/grids.py`) and rerun their runs."
        )
    text = (
        f"**Baseline choice**: {users} use {incumbent} for HER and HER+VDS alike. The rule keeps it unless "
        f"{challenger} is ahead in the paired comparison above, and {challenger} is not"
    )
    if compared.leader == incumbent:
        return text + f": {incumbent} is ahead."
    # ``compared`` is incumbent minus challenger: a negative mean leans to the challenger, without a verdict.
    leaning = f", though the mean leans to {challenger} ({-compared.mean:+.3f})" if compared.mean < 0 else ""
    return (
        text + f". The comparison is inconclusive{leaning}: {incumbent} stays by the rule, "
        "not because it was shown the stronger."
    )


def _is_twin(base: str, treatment: str, methods: Sequence[str]) -> bool:
    """Whether ``treatment`` is the curriculum twin of the HER method ``base`` among a grid's ``methods``: it
    differs only in its curriculum, and in options of its own (``[ensemble-size=5]``) only where no other method
    of that curriculum beside ``base`` competes for the name (parking's OMEGA with its cutoff, not an ablation's
    variants)."""
    if her_twin(treatment) != base:
        return False
    spec = parse_method(treatment)
    if not spec.ensemble and not spec.mega:
        return True
    return not [
        method
        for method in methods
        if method != treatment and her_twin(method) == base and parse_method(method).curriculum == spec.curriculum
    ]


def _versus(base: str, treatment: str) -> str:
    """``ddpg+her vs +vds``; a treatment whose name does not extend its twin's in full."""
    return f"{base} vs +{treatment[len(base) + 1 :]}" if treatment.startswith(f"{base}+") else f"{base} vs {treatment}"


def curriculum_twins(
    grids: dict[str, list[Run]] = GRIDS, order: Sequence[str] = DEFAULT_ORDER, results_dir: str = RESULTS_DIR
) -> list[tuple[str, str, str, str]]:
    """Every (env, HER method, its ``+vds``, ``+mega`` or ``+omega`` twin) that a grid defines, once per set of
    runs: grids whose runs of the two are the same runs, or a part of another's (an ablation's 3 MazeB seeds of
    ``main-mazes``' 5; a shorter budget of the same runs), count once, from the grid with the most finished runs,
    then the most runs (the first of ``order`` on a tie); grids with other runs (other seeds) each get their
    own row. A twin shares its HER method's configuration (``[original-her]`` in both) and may name an ensemble
    preset (``[authors-maze-ensemble]``); an ablation's variants (:func:`_is_twin`) are compared in their grid's
    section only. Returns ``(env, base, treatment, grid)``."""
    found: list[tuple[tuple[str, str, str], frozenset[str], tuple[int, int], str]] = []
    for grid in order:
        runs = grids[grid]
        for env in dict.fromkeys(run.env for run in runs):
            methods = list(dict.fromkeys(run.method for run in runs if run.env == env))
            pairs = [
                (base, treatment)
                for base, treatment in default_pairs(methods)
                if base in methods and _is_twin(base, treatment, methods)
            ]
            for base, treatment in pairs:
                twins = [run for run in runs if run.env == env and run.method in (base, treatment)]
                keys = frozenset(run.key for run in twins)
                rank = (sum(is_finished(run, results_dir) for run in twins), len(twins))
                pair = (env, base, treatment)
                same = [
                    i
                    for i, (other, other_keys, _, _) in enumerate(found)
                    if other == pair and (keys <= other_keys or other_keys <= keys)
                ]
                if not same:
                    found.append((pair, keys, rank, grid))
                elif rank > found[same[0]][2]:
                    found[same[0]] = (pair, keys | found[same[0]][1], rank, grid)
    named = [(env, base, treatment, grid) for (env, base, treatment), _, _, grid in found]
    return sorted(named, key=lambda twin: list(order).index(twin[3]))


def verdicts_section(
    grids: dict[str, list[Run]] = GRIDS,
    order: Sequence[str] = DEFAULT_ORDER,
    results_dir: str = RESULTS_DIR,
    tables: dict[str, Tables] | None = None,
) -> list[str]:
    """One row per task and curriculum: the curriculum against its HER twin, as the task's section compares them.

    :param tables: :func:`env_tables` by grid, where the caller has read them already; read here otherwise
    """
    tables = dict(tables or {})
    lines = [
        "## Verdicts: each curriculum against its HER twin",
        "",
        "Each task's comparison from the grid with most runs of it (the section of that grid has the per-seed",
        "differences and the notes); mean success over evaluations, on the paired seeds. The wall-clock ratios come",
        "from runs that did not always share the machine alike (the cost section measures them side by side), on",
        "the seeds where both twins trained on one thread; n/a: on none. A method's name means what its series'",
        "code trains: "
        + "; ".join(f"series {series_name(name)}: {note}" for name, note in sorted(SERIES_NOTES.items()))
        + ".",
        "",
        "| env | methods | grid | series | paired seeds | HER | +curriculum | +curriculum minus HER (95% bootstrap) "
        "| verdict | wall-clock ratio |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env, base, treatment, grid in curriculum_twins(grids, order, results_dir):
        versus = _versus(base, treatment)
        runs = [run for run in grids[grid] if run.env == env and run.method in (base, treatment)]
        if grid not in tables:
            tables[grid] = env_tables(grids[grid], results_dir)
        _, data = tables[grid][env]
        compared = verdict(data, base, treatment, env=env, defined=defined_seeds(runs))
        series = ", ".join(series_name(name) for name in sorted({run.series for run in runs}))
        if compared is None:
            finished = sum(is_finished(run, results_dir) for run in runs)
            lines.append(
                f"| {env} | {versus} | {grid} | {series} | 0 | | | | pending ({finished} of {len(runs)} runs finished) | |"
            )
            continue
        means = [float(np.mean([data[method]["area"][seed] for seed in compared.seeds])) for method in (base, treatment)]
        low, high = compared.interval
        chose = _seed_names(compared.chose)
        note = f" ({chose} chose the defaults)" if chose else ""
        lines.append(
            f"| {env} | {versus} | {grid} | {series} | {len(compared.seeds)} | {means[0]:.2f} | {means[1]:.2f} | "
            f"{compared.mean:+.3f} [{low:+.3f}, {high:+.3f}] | {compared.headline}{note} | {_ratio_cell(compared.ratio)} |"
        )
    return [*lines, ""]


def series_name(series: str) -> str:
    """A run series as the report names it (``Run.series``; ``""``: the runs from before series were kept)."""
    return series or "before 0.6"


def versions() -> str:
    """sb3_vds's version (from its source, whatever is installed) and its stack's."""
    names = ("stable-baselines3", "sb3-contrib", "gymnasium", "gymnasium-robotics", "mujoco", "torch", "numpy")
    found = [f"sb3_vds {__version__}"]
    for name in names:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            continue
    return ", ".join(found)


#: member-precision-mazeb's two VDS methods: float32 and bfloat16 members.
_MEMBERS_FLOAT32 = "ddpg+her+vds[authors-maze-ensemble,actor-precision=bfloat16]"
_MEMBERS_BFLOAT16 = "ddpg+her+vds[authors-maze-ensemble,actor-precision=bfloat16,member-precision=bfloat16]"

#: Comparisons of the grids whose methods :func:`default_pairs` does not pair (the baselines, without VDS).
PAIRS = {
    "baseline-mazeb": [("ddpg+her[sb3]", "ddpg+her"), ("ddpg+her[original-her]", "ddpg+her")],
    "baseline-fetchpush": [("ddpg+her[sb3]", "ddpg+her"), ("ddpg+her[original-her]", "ddpg+her")],
}
#: Comparisons besides :func:`default_pairs`' (member-precision-mazeb's question: bfloat16 members against float32).
EXTRA_PAIRS = {"member-precision-mazeb": [(_MEMBERS_FLOAT32, _MEMBERS_BFLOAT16)]}


#: The baseline grids decide the configuration of the others' HER runs: (incumbent, challenger, who uses it).
BASELINE_CHOICES = {
    "baseline-mazeb": ("ddpg+her", "ddpg+her[original-her]", "main-mazes and the MazeB grids"),
    "baseline-fetchpush": ("ddpg+her", "ddpg+her[original-her]", "main-fetchpush's runs"),
}


#: The grids that choose VDSCallback's ensemble defaults: (the method the defaults train, the grid that judges them
#: on seeds that took no part).
DEFAULT_CHOICES = {"ensemble-defaults-mazeb": ("ddpg+her+vds", "authors-default-mazes")}


def default_choice(incumbent: str, judge: str, data: dict[str, dict]) -> str:
    """Which ensemble the defaults should be: the VDS method of the grid with the highest mean success over
    evaluations on the seeds every VDS method finished, where it is also ahead of the incumbent in their paired
    comparison (:func:`verdict`, the threshold of every verdict); else the incumbent stays.

    :param incumbent: the method VDSCallback's current defaults train (no bracket)
    :param judge: the grid that compares the chosen defaults with HER on other seeds
    :param data: :func:`method_table`'s per-method data of the choice grid's env
    """
    vds = {method: d["area"] for method, d in data.items() if parse_method(method).curriculum == "vds"}
    seeds = sorted(set.intersection(*(set(area) for area in vds.values()))) if vds else []
    if incumbent not in vds or not seeds:
        return f"**Default choice**: not made yet; {incumbent} and the other ensembles have no seeds in common."
    means = {method: float(np.mean([area[seed] for seed in seeds])) for method, area in vds.items()}
    ranked = sorted(means, key=lambda method: -means[method])
    listed = ", ".join(f"{method} {means[method]:.2f}" for method in ranked)
    text = f"**Default choice** (mean success over evaluations on {_seed_names(seeds)}: {listed}): "
    if ranked[0] == incumbent:
        return text + (
            f"VDSCallback's defaults ({incumbent}) have the highest and stay. {judge} compares them with HER on "
            "seeds that took no part."
        )
    compared = verdict(data, incumbent, ranked[0])
    if compared is None or compared.leader != ranked[0]:
        return text + (
            f"{ranked[0]} has the highest, but is not ahead of VDSCallback's defaults ({incumbent}) in their paired "
            f"comparison: the defaults stay by the rule, not because they were shown the stronger. {judge} compares "
            "them with HER on seeds that took no part."
        )
    return text + (
        f"{ranked[0]} has the highest and is ahead of {incumbent}, so VDSCallback's defaults (`ENSEMBLE_DEFAULTS` in "
        f"`sb3_vds/her/presets.py`) must switch to it and {judge} must be rerun."
    )


def default_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    """Each VDS method against its HER twin (``ddpg+her+vds[ensemble-size=5]`` against ``ddpg+her``) and each VDS
    variant against the default VDS (``ddpg+her+vds``)."""
    pairs = []
    for method in sorted(methods):
        twin = her_twin(method)
        if twin is None:
            continue
        pairs.append((twin, method))
        plain = format_method(dataclasses.replace(parse_method(method), ensemble_preset="default", ensemble=()))
        if plain != method:
            pairs.append((plain, method))
    return pairs


def run_notes(runs: Sequence[Run], data: dict[str, dict]) -> list[str]:
    """The finished runs' ``note`` (how a run's training differs from its key), one line per distinct note,
    from the summaries :func:`method_table` read."""
    summaries = {run.key: summary for d in data.values() for run, summary in zip(d["runs"], d["summaries"], strict=True)}
    by_note: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        if summaries[run.key].get("note"):
            by_note[summaries[run.key]["note"]].append(f"{run.method} s{run.seed}")
    return [f"- Note on {', '.join(keys)} ({runs[0].env}): {note}." for note, keys in by_note.items()]


def unfinished(runs: Sequence[Run]) -> str | None:
    """The grid's runs of one env that have not finished, by method."""
    by_method: dict[str, list[str]] = defaultdict(list)
    for run in runs:
        if not is_finished(run):
            by_method[run.method].append(f"s{run.seed}")
    if not by_method:
        return None
    return "- Not finished yet: " + "; ".join(f"{method} {', '.join(seeds)}" for method, seeds in by_method.items()) + "."


def _counted(summaries: Sequence[dict], key: str, missing: str) -> str:
    """How many of the summaries have which value of ``key`` (``missing`` where they lack it)."""
    counts: dict[str, int] = defaultdict(int)
    for summary in summaries:
        counts[summary.get(key, missing)] += 1
    return ", ".join(f"{value} for {count}" for value, count in sorted(counts.items()))


def finished_versions(summaries: Sequence[dict]) -> str:
    """How many of the runs finished with which sb3_vds (recorded from 0.3.1 on)."""
    return _counted(summaries, "sb3_vds_version", "not recorded (before 0.3.1)")


def finished_cpus(summaries: Sequence[dict]) -> str:
    """How many of the runs trained on which CPU model (recorded by sb3_vds 0.6 from commit e2e9e4e on; a run resumed
    on another model names both, ``A + B``, from sb3_vds 0.6's run segments on, before them the model that finished)."""
    return _counted(summaries, "cpu", "not recorded")


def finished_commits(summaries: Sequence[dict]) -> str:
    """How many of the runs each commit trained whole (recorded by the benchmark runner from sb3_vds 0.6 on, for runs
    it trained from step 0 with one clean commit: ``benchmarks.run_grid.code_commit``)."""
    short = [{"code_commit": summary["code_commit"][:10]} if "code_commit" in summary else {} for summary in summaries]
    return _counted(short, "code_commit", "none (not recorded, several commits or a modified checkout)")


def seed_range(seeds: Iterable[int]) -> str:
    """Seeds as ranges: ``s0-4``, ``s10-14``, ``s0, s2``."""
    ordered = sorted(set(seeds))
    spans: list[list[int]] = []
    for seed in ordered:
        if spans and seed == spans[-1][-1] + 1:
            spans[-1].append(seed)
        else:
            spans.append([seed])
    return ", ".join(f"s{span[0]}-{span[-1]}" if len(span) > 2 else ", ".join(f"s{x}" for x in span) for span in spans)


def steps_name(steps: int) -> str:
    """A budget as the report writes it: ``500``, ``20k``, ``1M``."""
    if steps >= 1_000_000 and steps % 100_000 == 0:
        return f"{steps / 1_000_000:g}M"
    return f"{steps / 1000:g}k" if steps >= 1000 and steps % 100 == 0 else str(steps)


def setup_sentence(runs: Sequence[Run]) -> str:
    """The grid's envs and seeds, methods, budgets and evaluations, from its runs."""
    methods = list(dict.fromkeys(run.method for run in runs))
    by_env = runs_by_env(runs)
    budgets = {
        env: "; ".join(
            f"{steps_name(steps)} steps, {episodes} evaluation episodes every {steps_name(freq)}"
            for steps, episodes, freq in sorted({(run.timesteps, run.eval_episodes, run.eval_freq) for run in env_runs})
        )
        for env, env_runs in by_env.items()
    }
    seeds = {env: seed_range(run.seed for run in env_runs) for env, env_runs in by_env.items()}
    if len(set(budgets.values())) == 1:
        where = f"{', '.join(f'{env} {seeds[env]}' for env in by_env)} ({next(iter(budgets.values()))})"
    else:
        where = "; ".join(f"{env} {seeds[env]} ({budgets[env]})" for env in by_env)
    return f"Runs: {where}. Methods: {', '.join(f'`{m}`' for m in methods)}."


def shared_sentences(grid: str, grids: dict[str, list[Run]] = GRIDS, order: Sequence[str] = DEFAULT_ORDER) -> list[str]:
    """Which of the grid's runs belong to a grid before it in ``order`` (each run named once, by the first)."""
    before = order[: order.index(grid)] if grid in order else [g for g in grids if g != grid]
    owner: dict[str, str] = {}
    for other in before:
        for run in grids.get(other, []):
            owner.setdefault(run.key, other)
    shared: dict[str, list[Run]] = defaultdict(list)
    for run in grids[grid]:
        if run.key in owner:
            shared[owner[run.key]].append(run)
    sentences = []
    for other, runs in shared.items():
        what = "; ".join(
            f"{', '.join(f'`{m}`' for m in dict.fromkeys(r.method for r in env_runs))} on {env} "
            f"{seed_range(r.seed for r in env_runs)}"
            for env, env_runs in runs_by_env(runs).items()
        )
        sentences.append(f"Shared with {other} ({len(runs)} {'run' if len(runs) == 1 else 'runs'}): {what}.")
    return sentences


def cost_sentences(runs: Sequence[Run], rows: Sequence[dict[str, str]]) -> list[str]:
    """What ``benchmarks.cost`` measured for the grid's VDS runs: the newest cost row of each env and ensemble
    preset, of a version of the runs' series, for runs in the default configuration (the one ``benchmarks.cost``
    trains) with the grids' DummyVecEnv that change no ensemble setting beyond the preset."""
    newest = {
        (run.env, run.algo, run.ensemble_preset, run.series): row
        for run in runs
        if (row := measured_cost(run, rows)) is not None
    }
    cells = []
    for (env, _, preset, _), row in sorted(newest.items()):
        where = f", {cpu_name(row)}" if row.get("cpu") else ""
        pairs = f", median of {row['repeats']} pairs, {row['ratio_range']}" if row.get("ratio_range") else ""
        cells.append(
            f"VDS with the `{preset}` ensemble {row['ratio']}x HER's wall-clock on {env} "
            f"({steps_name(int(row['timesteps']))} steps{pairs}, sb3_vds {row['sb3_vds']}{where})"
        )
    if not cells:
        return []
    return [f"Cost measured side by side by `benchmarks.cost` (the cost section has the rows): {'; '.join(cells)}."]


def description_lines(
    grid: str,
    summaries: Sequence[dict],
    grids: dict[str, list[Run]] = GRIDS,
    cost_rows: Sequence[dict[str, str]] | None = None,
) -> list[str]:
    """The grid's paragraph: what it asks (:data:`~benchmarks.descriptions.DESCRIPTIONS`), its runs, what its VDS
    runs cost (``cost_rows``: ``cost.csv``'s, read when None), the runs it shares, how its series trained VDS's
    ensemble, what the versions that trained its runs lacked, its caveats."""
    runs = grids[grid]
    description = DESCRIPTIONS[grid]
    sentences = [description.question, setup_sentence(runs), *description.conditions]
    sentences += cost_sentences(runs, read_result_rows("cost.csv") if cost_rows is None else cost_rows)
    sentences += shared_sentences(grid, grids)
    # How its series trained VDS's ensemble, where it has VDS runs.
    series = sorted({run.series for run in runs if run.curriculum == "vds"})
    sentences += [f"Series {series_name(name)}: {SERIES_NOTES[name]}." for name in series]
    counts: dict[str, int] = defaultdict(int)
    for summary in summaries:
        counts[summary.get("sb3_vds_version", "")] += 1
    sentences += [
        f"{counts[version]} of its finished runs ended with sb3_vds {version}, whose training differed: {note}."
        for version, note in VERSION_NOTES.items()
        if counts.get(version)
    ]
    sentences += list(description.caveats)
    return [" ".join(sentences), ""]


def grid_section(grid: str, tables: Tables | None = None, cost_rows: Sequence[dict[str, str]] | None = None) -> list[str]:
    """The grid's section: a table, a plot and the verdicts per env.

    :param tables: the grid's :func:`env_tables`, where the caller has read them already; read here otherwise
    :param cost_rows: ``cost.csv``'s rows, likewise
    """
    runs = GRIDS[grid]
    finished = [run for run in runs if is_finished(run)]
    tables = tables if tables is not None else (env_tables(runs) if finished else {})
    # method_table read every finished run's summary already (env_tables): no second read of the files.
    summaries = [summary for _, data in tables.values() for d in data.values() for summary in d["summaries"]]
    lines = [f"## {grid}", "", *description_lines(grid, summaries, cost_rows=cost_rows)]
    if not finished:
        return [*lines, f"No finished run yet ({len(runs)} defined): `python -m benchmarks.run_grid --grid {grid}`.", ""]
    lines.append(f"{len(finished)} of {len(runs)} runs finished. Command: `python -m benchmarks.run_grid --grid {grid}`; "
                 "each run's exact command is in its `summary.json`.")  # fmt: skip
    example = load(finished[0])[2].get("command")
    if example:
        lines += ["", f"For example: `{example}`"]
    lines.append("")
    for env, env_runs in runs_by_env(runs).items():
        table, data = tables[env]
        if not data:
            continue
        lines += [f"### {env}", "", *table, ""]
        # The runs the tables read (a run that a grid finishes meanwhile waits for the next report).
        read = {run.key for d in data.values() for run in d["runs"]}
        done = [run for run in env_runs if run.key in read]
        plot_name = f"{grid}_{env}.png"
        plot_runs(
            [result_dir(run) for run in done],
            os.path.join(PLOTS_DIR, plot_name),
            f"{env} ({grid})",
            max_timesteps=max(run.timesteps for run in done),
        )
        lines += [f"![{env}](plots/{plot_name})", ""]
        # Pairs from every method the grid defines, so that a comparison still waiting for runs says so.
        methods = {run.method for run in env_runs}
        pairs = PAIRS.get(grid, [pair for pair in default_pairs(sorted(methods)) if set(pair) <= methods])
        pairs += EXTRA_PAIRS.get(grid, [])
        defined = defined_seeds(env_runs)
        verdicts = {pair: verdict(data, *pair, env=env, defined=defined) for pair in pairs}
        lines += [f"- {compared.text}" for compared in verdicts.values() if compared is not None]
        waiting_for = pending(data, pairs)
        lines += [f"- {waiting_for}"] if waiting_for else []
        if grid in BASELINE_CHOICES:
            incumbent, challenger, users = BASELINE_CHOICES[grid]
            lines.append(f"- {baseline_choice(incumbent, challenger, users, verdicts.get((challenger, incumbent)))}")
        if grid in DEFAULT_CHOICES:
            lines.append(f"- {default_choice(*DEFAULT_CHOICES[grid], data)}")
        shares = {method: list(d["unreachable"].values()) for method, d in data.items()}
        # Every method's, where any chose an unreachable goal (MEGA's 0.000 included); none on envs without them.
        shares = {m: v for m, v in shares.items() if v} if any(max(v, default=0) > 0 for v in shares.values()) else {}
        for method, values in sorted(shares.items()):
            lines.append(f"- Share of chosen training goals that are unreachable, {method}: {fmt_interval(values, 3)}.")
        if shares:
            lines += [f"- {text}" for pair in pairs if (text := share_difference(data, *pair, defined=defined))]
        choice = {
            method: [share for summary in d["summaries"] if (share := goal_choice_share(summary)) is not None]
            for method, d in sorted(data.items())
            if parse_method(method).curriculum != "uniform"
        }
        cells = [
            f"{method} {100 * np.mean(values):.1f}% (largest {100 * max(values):.1f}%, {_seeds(len(values))})"
            for method, values in choice.items()
            if values
        ]
        # Where curricula are compared (VDS's share alone is in "Goal choice over whole runs").
        if len({parse_method(method).curriculum for method in choice}) > 1:
            lines.append(
                "- Goal choice's share of the training wall-clock (candidates, scoring, setting goals; MEGA and "
                f"OMEGA: and their density fits), mean over seeds: {'; '.join(cells)}."
            )
        lines += run_notes(done, data)
        waiting = unfinished(env_runs)
        lines += [waiting] if waiting else []
        lines.append("")
    hours = sum(core_seconds(summary)[0] for summary in summaries) / 3600
    eval_hours = sum(core_seconds(summary)[1] for summary in summaries) / 3600
    lines += [
        f"Time of the finished runs: {hours:.1f} CPU-hours of training and {eval_hours:.1f} of evaluation "
        "(counted as in the time table at the top; runs shared with other grids count in each). "
        f"sb3_vds version at the end of each run: {finished_versions(summaries)}. "
        f"CPU of each run (that of its last process where earlier ones went unrecorded): {finished_cpus(summaries)}. "
        f"Commit that trained each run: {finished_commits(summaries)}.",
        "",
    ]
    return lines


def time_section(
    order: Sequence[str] = DEFAULT_ORDER, grids: dict[str, list[Run]] = GRIDS, results_dir: str = RESULTS_DIR
) -> list[str]:
    """CPU-hours per grid, each run's hours counted once: in the first grid (in report order) that has it,
    and a run that a later grid continues to a larger budget counts its extra steps there."""
    counted: dict[str, tuple[float, float]] = {}
    rows = []
    for grid in order:
        new_runs, train, evaluation = 0, 0.0, 0.0
        finished = [run for run in grids[grid] if is_finished(run, results_dir)]
        for run in finished:
            summary = load(run, results_dir)[2]
            before = counted.get(run.key, (0.0, 0.0))
            now = core_seconds(summary)
            if now[0] > before[0]:
                new_runs += run.key not in counted
                train += now[0] - before[0]
                evaluation += max(now[1] - before[1], 0.0)
                counted[run.key] = now
        rows.append(f"| {grid} | {len(finished)} of {len(grids[grid])} | {new_runs} | {train / 3600:.1f} | "
                    f"{evaluation / 3600:.1f} |")  # fmt: skip
    total = [sum(value[i] for value in counted.values()) / 3600 for i in (0, 1)]
    return [
        "## Time per grid",
        "",
        "CPU-hours of the finished runs (one core each, two runs at a time; a run given more torch threads",
        "counts a core per thread), each run counted once: in the first grid below that has it; a run that a",
        "later grid continues to a larger budget counts its extra steps there.",
        "",
        "| grid | runs finished | runs first counted here | training CPU-hours | evaluation CPU-hours |",
        "|---|---|---|---|---|",
        *rows,
        f"| all | {len(counted)} distinct | {len(counted)} | {total[0]:.1f} | {total[1]:.1f} |",
        "",
    ]


def other_runs_section(grids: dict[str, list[Run]] = GRIDS, results_dir: str = RESULTS_DIR) -> list[str]:
    """Committed runs that no grid defines (superseded runs kept for the record), so none goes unreported."""
    keys = {run.key for runs in grids.values() for run in runs}
    root = os.path.join(results_dir, "runs")
    found = []
    for dirpath, _, filenames in sorted(os.walk(root)):
        key = os.path.relpath(dirpath, root)
        if "summary.json" in filenames and key not in keys:
            with open(os.path.join(dirpath, "summary.json")) as file:
                summary = json.load(file)
            note = f" {summary['note'][0].upper()}{summary['note'][1:]}." if summary.get("note") else ""
            cores = command_threads(summary)
            threads = f" on {cores} threads" if cores != 1 else ""
            found.append(f"- `{key}`: {summary['timesteps']} steps, {summary['wall_seconds'] / 60:.1f} min{threads}.{note}")
    if not found:
        return []
    return [
        "## Other committed runs",
        "",
        "In `benchmarks/results/runs/` but in no grid (not in any table above):",
        "",
        *found,
        "",
    ]


def read_result_rows(name: str) -> list[dict[str, str]]:
    """Rows of ``benchmarks/results/<name>``; none if the benchmark has not been run."""
    path = os.path.join(RESULTS_DIR, name)
    if not os.path.exists(path):
        return []
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def _ratio(row: dict[str, str]) -> str:
    """A cost row's ratio; of several pairs, the median's and the range (cost.csv of sb3_vds >= 0.5.6)."""
    if not row.get("ratio_range"):
        return row["ratio"]
    return f"{row['ratio']} (pairs {row['ratio_range']}, median of {row['repeats']})"


def _cost_rows(rows: Sequence[dict[str, str]]) -> list[str]:
    lines = [
        "| sb3_vds | curriculum | algo | env | vec env | steps | VDS settings | HER s | HER+curriculum s | ratio | "
        "updates s | scoring s | candidates s | set goal s | goal choice share |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        curriculum = row.get("curriculum") or "vds"
        keys = ("curriculum_update_seconds", "candidate_seconds", "scoring_seconds", "set_goal_seconds")
        choice = goal_choice_seconds(curriculum, *(float(row[key]) for key in keys))
        lines.append(
            f"| {row.get('sb3_vds', '')} | {curriculum} | {row['algo']} | {row['env']} | {row['vec_env']} | "
            f"{row['timesteps']} | {row['ensemble_preset'] or 'n/a'} | {row['her_seconds']} | {row['curriculum_seconds']} | "
            f"{_ratio(row)} | {row['curriculum_update_seconds']} | {row['scoring_seconds']} | "
            f"{row['candidate_seconds']} | {row['set_goal_seconds']} | "
            f"{100 * choice / float(row['curriculum_seconds']):.1f}% |"
        )
    return lines


def _seeds(count: int) -> str:
    return f"{count} seed{'s' if count != 1 else ''}"


def goal_choice_section(
    order: Sequence[str] = DEFAULT_ORDER, grids: dict[str, list[Run]] = GRIDS, results_dir: str = RESULTS_DIR
) -> list[str]:
    """Goal choice's share of the wall-clock of every finished run (each counted once), per curriculum."""
    shares: dict[str, dict[str, float]] = defaultdict(dict)
    for grid in order:
        for run in grids[grid]:
            if is_finished(run, results_dir) and run.key not in shares[run.curriculum]:
                share = goal_choice_share(load(run, results_dir)[2])
                if share is not None:
                    shares[run.curriculum][run.key] = share
    rows = [
        f"| {curriculum} | {len(values)} | {100 * np.mean(list(values.values())):.2f}% | "
        f"{100 * max(values.values()):.2f}% ({max(values, key=values.__getitem__)}) |"
        for curriculum in CURRICULA
        if (values := shares.get(curriculum))
    ]
    if not rows:
        return []
    return [
        "### Goal choice over whole runs",
        "",
        "Share of each finished grid run's training wall-clock spent choosing goals: drawing candidates, scoring",
        "them, setting the goals, and for MEGA and OMEGA the fits of their densities (and alpha), which serve only",
        "the goal choice. VDS's ensemble updates are its training cost, in the tables above. Runs of two grids",
        "count once; they trained two at a time on the two cores, as the grids do.",
        "",
        "| curriculum | runs | mean share | largest share (run) |",
        "|---|---|---|---|",
        *rows,
        "",
    ]


def _version_key(version: str) -> Version:
    return Version(version)


def cpu_name(row: dict[str, str]) -> str:
    """A cost or precision row's CPU: its model, with the bfloat16 instructions torch found where the row records
    them (``cpu_bfloat16``, sb3_vds >= 0.6.0)."""
    cpu = row.get("cpu") or "not recorded"
    return f"{cpu} (bfloat16 instructions: {row['cpu_bfloat16']})" if row.get("cpu_bfloat16") else cpu


def _measured_where(rows: Sequence[dict[str, str]]) -> str:
    """On which CPU the cost rows were measured, and how many other processes ran beside their pairs (cost.csv of
    sb3_vds >= 0.6 records both)."""
    cpus = sorted({cpu_name(row) for row in rows})
    text = f"measured on {', '.join(cpus)}"
    others = [float(row["other_running"]) for row in rows if row.get("other_running")]
    if others:
        low, high = f"{min(others):.1f}", f"{max(others):.1f}"
        spread = low if low == high else f"{low} to {high}"
        recorded = f"{len(others)} of {len(rows)} rows; the rest did not record it" if len(others) < len(rows) else "every row"
        text += f"; other processes running beside a pair, on average: {spread} ({recorded})"
        if max(others) >= 0.5:
            text += ": the seconds there are slower than on an idle machine, the ratios of two runs sharing it alike compare"
    return text


def cost_section(rows: Sequence[dict[str, str]] | None = None) -> list[str]:
    """The cost tables, from ``cost.csv``'s ``rows`` (read when None)."""
    rows = read_result_rows("cost.csv") if rows is None else rows
    if not rows:
        return []
    # The newest version measured (a release that changed nothing the cost depends on is not re-measured).
    version = max((row["sb3_vds"] for row in rows if row.get("sb3_vds")), key=_version_key)
    current = [row for row in rows if row.get("sb3_vds") == version]
    earlier = [row for row in rows if row.get("sb3_vds") != version]
    lines = [
        "## Cost of the curricula",
        "",
        "HER and HER+curriculum trained side by side in one invocation (`python -m benchmarks.cost`: separate",
        "processes started together, 1 torch thread each, so neither has a spare core: VDS's ensemble updates run",
        "in its training loop, `--background-updates off`); wall-clock excludes evaluation. The breakdown is the",
        "curriculum run's: updates are VDS's ensemble updates or MEGA's and OMEGA's density and alpha fits; the",
        "goal choice share is scoring, candidates, setting goals and (MEGA, OMEGA) the fits over the run's",
        "wall-clock. VDS settings: `default` is the VDSCallback defaults of the row's sb3_vds, then the options",
        "its command changed.",
        "",
    ]
    if current:
        newer = "" if version == __version__ else f" (the newest version measured; the report's is {__version__})"
        lines += [f"sb3_vds {version}{newer}, {_measured_where(current)}:", ""]
        lines += _cost_rows(current)
        lines += ["", "Commands: " + "; ".join(f"`{row['command']}`" for row in current), ""]
    if earlier:
        lines += [
            "Earlier versions (other sessions; their VDS settings are those versions' defaults; sb3_vds 0.1.0 also ran",
            "the actor on the current observations of every ensemble batch, which 0.2.0 no longer does):",
            "",
        ]
        lines += _cost_rows(earlier)
        lines += ["", "Commands: " + "; ".join(f"`{row['command']}`" for row in earlier), ""]
    return lines + speed_section() + ensemble_precision_section() + goal_choice_section()


def ensemble_precision_section() -> list[str]:
    rows = read_result_rows("ensemble_precision.csv")
    if not rows:
        return []
    lines = [
        "### The ensemble's training cycle by precision",
        "",
        "`python -m benchmarks.ensemble_precision`: one training cycle of the value ensemble (`QEnsemble.train_steps`",
        "on the preset's updates per cycle) with the actor's passes and the members' training passes each in float32",
        "or bfloat16 (`actor_precision`, `member_precision`), the same weights and batches, rounds of all four on one",
        "torch thread; the median cycle and float32's median over it. `other runnable` counts the processes that ran",
        "beside the measurement.",
        "",
        "| sb3_vds | env | preset | updates x rows per member | actor | members | cycle s (range) | float32 / this "
        "| CPU | other runnable |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['sb3_vds']} | {row['env']} | {row['ensemble_preset']} | {row['updates_per_cycle']} x "
            f"{row['rows_per_member']} | {row['actor_precision']} | {row['member_precision']} | {row['cycle_seconds']} "
            f"({row['cycle_seconds_range']}) | {row['float32_over_this']} | {cpu_name(row)} | {row['other_running']} |"
        )
    commands = list(dict.fromkeys(row["command"] for row in rows))
    lines += ["", "Commands: " + "; ".join(f"`{command}`" for command in commands), ""]
    return lines


def shadow_ensembles_section() -> list[str]:
    rows = read_result_rows("shadow_ensembles.csv")
    if not rows:
        return []
    lines = [
        "## Shadow ensembles: the same batches, the same candidates",
        "",
        "`python -m benchmarks.shadow_ensembles`: DDPG+HER+VDS chooses its goals with one ensemble (`chooser`); each",
        "shadow, the same ensemble but for the settings it names, trains on the chooser's batches and scores the",
        "chooser's candidates at each goal choice. `init_seed=S` starts a float32 shadow from other weights: the",
        "spread between two ensembles that differ only by chance. Per ensemble: the share of p's mass on unreachable",
        "candidates, and the correlation of its disagreement with the chooser's over each choice's candidates, both",
        "averaged over the choices.",
        "",
        "| sb3_vds | env | seed | steps | preset | ensemble | choices | unreachable candidates | p's mass on them "
        "| correlation with the chooser | CPU |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['sb3_vds']} | {row['env']} | {row['seed']} | {row['timesteps']} | {row['ensemble_preset']} | "
            f"{row['ensemble']} | {row['choices']} | {row['unreachable_candidates']} | {row['unreachable_mass']} | "
            f"{row['correlation_with_chooser']} | {row['cpu']} |"
        )
    commands = list(dict.fromkeys(row["command"] for row in rows))
    lines += ["", "Commands: " + "; ".join(f"`{command}`" for command in commands), ""]
    return lines


def speed_section() -> list[str]:
    rows = read_result_rows("speed.csv")
    if not rows:
        return []
    lines = [
        "### Env steps per second, each run alone",
        "",
        "`python -m benchmarks.speed`: plain SB3 (`--config sb3`: its `MultiInputPolicy` at the paper's 3 x 256",
        "and batch 256, no stabilisers), sb3_vds's default configuration (the original HER's stabilisers, fused",
        "Adam) and the same with VDS, its ensemble updates on the core the run leaves free (`spare core`: a",
        "worker process from sb3_vds 0.5.3 on, a worker thread in 0.5.2) or in the training loop; one after the",
        "other, each alone on one torch thread, the same seed and budget.",
        "",
        "| sb3_vds | env | steps | method | wall-clock s | env steps/s | relative to plain SB3 | relative to sb3_vds HER |",
        "|---|---|---|---|---|---|---|---|",
    ]
    her = {
        (row["sb3_vds"], row["env"], row["timesteps"], row["method"].split(" ")[1].split("+")[0]): float(
            row["steps_per_second"]
        )
        for row in rows
        if row["method"].startswith("sb3_vds ") and row["method"].endswith("+her")
    }
    for row in rows:
        algo = row["method"].split(" ")[1].split("+")[0]
        base = her.get((row["sb3_vds"], row["env"], row["timesteps"], algo))
        to_her = f"{float(row['steps_per_second']) / base:.3f}" if base else "n/a"
        lines.append(
            f"| {row['sb3_vds']} | {row['env']} | {row['timesteps']} | {row['method']} | {row['wall_seconds']} | "
            f"{row['steps_per_second']} | {row['relative_to_sb3']} | {to_her} |"
        )
    lines += ["", "Commands: " + "; ".join(f"`{row['command']}`" for row in rows), ""]
    return lines


def candidates_section() -> list[str]:
    rows = read_result_rows("candidate_sampling.csv")
    if not rows:
        return []
    lines = [
        "## Drawing candidates on the robotics tasks",
        "",
        "N candidates per episode start with sb3_vds's vectorised samplers against N calls of the env's own",
        "`_sample_goal`, and the env time of one episode of random actions (`python -m benchmarks.candidates`).",
        "",
        "| env | N | vectorised ms | N x _sample_goal ms | episode env ms | vectorised share of the episode |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        share = 100 * float(row["vectorised_share_of_episode"])
        lines.append(
            f"| {row['env']} | {row['n_candidates']} | {row['vectorised_ms']} | {row['looped_ms']} | "
            f"{row['episode_env_ms']} | {share:.2f}% |"
        )
    return [*lines, ""]


def fault_injection_section() -> list[str]:
    """The fault-injection benchmark's two sets (``benchmarks/results/fault_injection*.csv``)."""
    kills, signals = read_result_rows("fault_injection.csv"), read_result_rows("fault_injection_signals.csv")
    if not kills and not signals:
        return []
    lines = [
        "## Fault injection",
        "",
        "A real `python -m sb3_vds.train` run (MazeA-v0, VDS, a 16-unit policy and a tiny ensemble, 400 steps, an",
        "evaluation and a checkpoint every 100) is interrupted at each instant (from outside: at a fraction of the",
        "fastest of 3 uninterrupted runs' wall-clock), then resumed until it finishes; a trial is ok when the",
        "run ends with the uninterrupted run's evaluation rows, each once, the rows its checkpoint covered unchanged,",
        "progress.csv's steps, the summary and a final model that loads (`benchmarks/fault_injection.py` says more).",
        "",
        "| set | command | trials | interrupted | ok | seconds per trial (mean) |",
        "|---|---|---|---|---|---|",
    ]
    for name, points, rows in (
        ("SIGKILL", "kill", kills),
        ("signals, failed writes, a concurrent resume", "signals", signals),
    ):
        if not rows:
            continue
        hit = sum(row["interrupted"] == "True" for row in rows)
        ok = sum(row["ok"] == "True" for row in rows)
        seconds = np.mean([float(row["seconds"]) for row in rows])
        lines.append(
            f"| {name} | `python -m benchmarks.fault_injection --points {points} --jobs 2` | {len(rows)} | {hit} | {ok} | "
            f"{seconds:.0f} |"
        )
    if signals:
        lines += ["", "| instant | interrupted | resumes | ok | problem |", "|---|---|---|---|---|"]
        lines += [
            f"| `{row['point']}` | {row['interrupted']} | {row['resumes']} | {row['ok']} | {row['problem'] or '-'} |"
            for row in signals
        ]
    lines += [
        "",
        "An instant not reached (interrupted False) is a signal or kill from outside that came after the run had",
        "finished: under another load than the reference run's, the run took less time than the fraction assumed.",
        "",
    ]
    return lines


def memory_section() -> list[str]:
    """The memory trace (``benchmarks/results/memory_trace.csv``, ``python -m benchmarks.memory_trace``)."""
    rows = read_result_rows("memory_trace.csv")
    if len(rows) < 2:
        return []
    rss = [float(row["rss_mb"]) for row in rows]
    half = len(rows) // 2
    files = [int(row["open_files"]) for row in rows]
    steps = [int(row["timesteps"]) for row in rows]
    per_1000 = (rss[-1] - rss[half]) / max(steps[-1] - steps[half], 1) * 1000
    return [
        "## Memory over a long run",
        "",
        f"A MazeA-v0 VDS run at the CLI's defaults with a checkpoint every 200 steps, sampled every "
        f"{float(rows[1]['seconds']) - float(rows[0]['seconds']):.0f} s for {float(rows[-1]['seconds']) / 60:.0f} "
        f"minutes ({steps[-1]} steps; `python -m benchmarks.memory_trace --minutes 30 --interval 30`; "
        "`benchmarks/plots/memory_trace.png`).",
        "",
        "| | first sample | middle | last | min | max |",
        "|---|---|---|---|---|---|",
        f"| RSS of the training process (MB) | {rss[1]:.0f} | {rss[half]:.0f} | {rss[-1]:.0f} | {min(rss[1:]):.0f} | "
        f"{max(rss):.0f} |",
        f"| open file descriptors | {files[1]} | {files[half]} | {files[-1]} | {min(files[1:])} | {max(files)} |",
        "",
        f"Second half of the run: {per_1000:+.2f} MB per 1000 steps; the peaks are samples taken during a checkpoint write.",
        "",
        *_before_fix_line(),
    ]


def _before_fix_line() -> list[str]:
    rows = read_result_rows("memory_trace_before_fix.csv")
    if len(rows) < 3:
        return []
    first, last = rows[1], rows[-1]
    return [
        "Before 0.6 the action-L2 gradient hook kept every actor update's output alive: the same trace of that code "
        f"(commit 260141e; `--minutes 5 --interval 15`, `benchmarks/results/memory_trace_before_fix.csv`) rose from "
        f"{float(first['rss_mb']):.0f} MB at {first['timesteps']} steps to {float(last['rss_mb']):.0f} MB at "
        f"{last['timesteps']}.",
        "",
    ]


def main() -> int:
    """Write RESULTS.md."""
    lines = [
        "# sb3_vds benchmark results",
        "",
        "Generated by `python -m benchmarks.report` from the files in `benchmarks/results/`; do not edit by hand.",
        "Success is measured on the environment's own uniform goal distribution (100 evaluation episodes unless",
        "the grid says otherwise), never on the curriculum's goals; MazeC's `success_rate` counts reachable goals.",
        "Intervals are 95% percentile bootstrap intervals of the mean over seeds. A verdict needs 3 paired seeds;",
        'at 3 the interval of the mean difference spans the smallest to the largest per-seed difference, so "ahead"',
        "there means ahead on every seed; with 5 seeds the interval is narrower than that range.",
        f"A mean difference under {MIN_EFFECT} is never called ahead: it is within one seed's evaluation noise.",
        "A comparison on part of the seeds its grid pairs is marked interim and decides nothing until the rest finish.",
        "",
        f"- Hardware: {os.cpu_count()} CPU cores, no GPU; two runs at a time, one torch thread each. The CPU model "
        "varies between sessions: each grid's section says which CPU its runs finished on where their summaries "
        "record it (runs trained by sb3_vds 0.6 after its series-0.6 grids were pinned; those grids' runs do not), "
        "and the cost table which CPU measured each row. A wall-clock ratio leaves out twins that other sb3_vds "
        "versions or CPUs trained, as far as their summaries record them.",
        f"- Versions where this report was generated: Python {platform.python_version()}, {versions()}. Each "
        "section says which sb3_vds its runs finished with.",
        "- Runner: `python -m benchmarks.run_grid --grid <grid>` (resumable); report: `python -m benchmarks.report`.",
        "- Methods are named as `python -m sb3_vds.train` names them (`sb3_vds.tools.naming`): `ddpg+her` and every method "
        "without a bracket use the default configuration, the original HER's stabilisers with a target update tau 0.05 "
        "per gradient step (SB3's convention); `[original-her]` is the original's exact settings "
        "(`--config original-her`), whose per-step tau equals its Polyak 0.95 once per 40-step cycle; `[sb3]` is "
        "plain SB3 DDPG (`--config sb3`); other brackets "
        "name the ensemble settings that differ from VDSCallback's defaults (`updates-per-step=0.25`: one update every fourth "
        "policy step; `hidden-sizes=256x256x256`; `paper-ensemble`: Appendix D's sizes; `authors-maze-ensemble`, "
        "`authors-fetch-ensemble`: the authors' value ensembles). The baseline sections say why the grids use the "
        "default. The grids of series 0.6 (run keys under `v0.6/`) train the ensemble as the authors' code does: its "
        "targets move by Polyak 0.95 once per training cycle, after the cycle's updates. Every earlier VDS run moved "
        "them by tau 0.05 after each of its updates, 20-40 times faster than the authors' schedule (not, as those "
        "versions said, the paper's Polyak 0.95), initialised its members as PyTorch does and used the policy's "
        "normaliser; their `disagreement=tanh` is tanh of the std, the series 0.6's tanh of the variance.",
        "- Evaluation episodes: the methods of one seed evaluate on the same episodes (the same eval env seeds). "
        "The runs of series 0.6 and earlier seeded eval env i with 10000 + seed + i, so seeds s and s + 1 shared "
        "nine of their ten eval envs' episodes: the seeds' success rates are less independent than their number "
        "says (a paired difference compares the same episodes either way). Grids started from a checkout with "
        "`sb3_vds.tools.experiment.eval_seed` give each seed a block of eval envs of its own.",
        "- Resumes: checkpoints before sb3_vds 0.3.0 kept only VDS's own generators, so a run resumed from one "
        "drew its starts, exploration noise, relabelling and (with uniform goals) its goals from its seed again, "
        "repeating its first episodes' draws on new weights and data; from 0.3.0 every stream continues.",
        "- Defaults chosen on these runs: VDSCallback's ensemble defaults of 0.5 were chosen on MazeB seeds 0-2 "
        "(ensemble-defaults-mazeb-per-update), and those same runs are MazeB's DDPG `ddpg+her+vds` s0-s2 in every "
        "other grid of 0.5; those of 0.6 are chosen on the same seeds by ensemble-defaults-mazeb (series 0.6). "
        "main-mazes' MazeB s3-s4, MazeB s10-14 and the other envs took no part in either choice.",
        "",
    ]
    tables = {grid: env_tables(GRIDS[grid]) for grid in DEFAULT_ORDER}
    lines += verdicts_section(tables=tables)
    lines += time_section()
    cost_rows = read_result_rows("cost.csv")
    lines += cost_section(cost_rows)
    lines += candidates_section()
    lines += fault_injection_section()
    lines += memory_section()
    lines += shadow_ensembles_section()
    for grid in DEFAULT_ORDER:
        lines += grid_section(grid, tables[grid], cost_rows)
    lines += other_runs_section()
    text = "\n".join(lines).rstrip() + "\n"
    atomic_write(os.path.join(HERE, "RESULTS.md"), lambda file: file.write(text))
    print("wrote", os.path.join(HERE, "RESULTS.md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
