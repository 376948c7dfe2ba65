"""Plots: ``python -m sb3_vds.plot RUN_DIRS... -o out.png [--heatmaps]``.

Success rate on uniform evaluation goals against env steps, one line per method and env: the mean over
seeds with a 95% bootstrap interval (runs of one method on one env are its seeds). Run directories are
those of ``python -m sb3_vds.train`` (or of the benchmark results), each with ``evaluations.csv`` and
``summary.json``. With ``--heatmaps``, the frontier maps saved by ``--heatmap-freq``
(``heatmaps/step_<N>.npz``) are rendered too.

Bad input (a directory without a run, a corrupt file, runs that cannot be one line, an unwritable ``-o``)
ends the command with status 2 and a one-line message; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import csv
import glob
import json
import math
import os
import sys
import traceback
import zipfile
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_vds.common.atomic_files import atomic_write
from sb3_vds.tools.arguments import CommandLineParser


class PlotError(ValueError):
    """Input the plots cannot be drawn from; the message names the file or option and the fix."""


def bootstrap_interval(
    values: np.ndarray, rng: np.random.Generator, n_boot: int = 2000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one value per seed).

    :param values: one value per seed
    :param rng: generator (fixed seed for reproducible plots)
    :param n_boot: bootstrap resamples
    :param level: coverage
    :return: low and high ends
    """
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return float(values[0]), float(values[0])
    means = rng.choice(values, size=(n_boot, len(values)), replace=True).mean(axis=1)
    alpha = (1 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def _no_run_error(run_dir: str) -> PlotError:
    if not os.path.isdir(run_dir):
        return PlotError(f"{run_dir} is not a directory: pass run directories of python -m sb3_vds.train.")
    inside = sorted(glob.glob(os.path.join(run_dir, "*", "summary.json")))
    hint = (
        f"; its subdirectories hold {len(inside)} run(s): pass those, e.g. {os.path.join(run_dir, '*')}"
        if inside
        else ": pass run directories of python -m sb3_vds.train"
    )
    return PlotError(f"{run_dir} holds no run (no summary.json and evaluations.csv){hint}.")


def read_summary(run_dir: str) -> dict:
    """The ``summary.json`` of a run directory, checked for the keys the plots need.

    :param run_dir: a run directory
    :return: the summary
    """
    path = os.path.join(run_dir, "summary.json")
    if not os.path.isfile(path) or not os.path.isfile(os.path.join(run_dir, "evaluations.csv")):
        raise _no_run_error(run_dir)
    try:
        with open(path) as file:
            summary = json.load(file)
    except json.JSONDecodeError as error:
        raise PlotError(
            f"{path} is not valid JSON ({error.msg}, line {error.lineno} column {error.colno}): "
            "repair it (or rerun the run) or leave the directory out."
        ) from error
    except (OSError, UnicodeDecodeError) as error:
        raise PlotError(f"{path} cannot be read ({error}): fix its permissions or leave the directory out.") from error
    if not isinstance(summary, dict):
        raise PlotError(f"{path} holds a {type(summary).__name__}, not an object with 'method' and 'env': leave it out.")
    for key in ("method", "env"):
        if not isinstance(summary.get(key), str) or not summary[key]:
            raise PlotError(f"{path} has no {key!r} name (got {summary.get(key)!r}): add it or leave the directory out.")
    return summary


def read_run(run_dir: str) -> tuple[str, str, dict[int, float]]:
    """Method, env and ``{timesteps: success_rate}`` of one run directory.

    :param run_dir: a directory holding ``summary.json`` and ``evaluations.csv``
    :return: the method, the env and the success rate at each evaluated step
    """
    summary = read_summary(run_dir)
    path = os.path.join(run_dir, "evaluations.csv")
    curve: dict[int, float] = {}
    try:
        with open(path, newline="") as file:
            reader = csv.DictReader(file)
            missing = [key for key in ("timesteps", "success_rate") if key not in (reader.fieldnames or [])]
            if missing:
                raise PlotError(f"{path} lacks the columns {missing} (header: {reader.fieldnames}): leave the directory out.")
            for row in reader:
                line = reader.line_num
                try:
                    step, value = float(row["timesteps"]), float(row["success_rate"])
                except (TypeError, ValueError) as error:
                    raise PlotError(
                        f"{path}, line {line}: timesteps={row['timesteps']!r}, success_rate={row['success_rate']!r} "
                        "are not both numbers: repair or delete the row."
                    ) from error
                if not (math.isfinite(step) and step == int(step) and step >= 0):
                    raise PlotError(
                        f"{path}, line {line}: timesteps={row['timesteps']!r} is not a step count: repair or delete the row."
                    )
                if not (0.0 <= value <= 1.0):
                    raise PlotError(
                        f"{path}, line {line}: success_rate={row['success_rate']!r} is not a rate in [0, 1]: "
                        "repair or delete the row."
                    )
                curve[int(step)] = value
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise PlotError(f"{path} cannot be read ({error}): repair it or leave the directory out.") from error
    return summary["method"], summary["env"], curve


def method_curves(curves: list[dict[int, float]], seed: int = 0) -> dict[str, np.ndarray]:
    """Mean and bootstrap interval over seeds at the steps every seed has."""
    if not curves:
        raise PlotError("method_curves needs at least one run's curve.")
    steps = sorted(set.intersection(*(set(curve) for curve in curves)))
    rng = np.random.default_rng(seed)
    values = np.array([[curve[step] for step in steps] for curve in curves])
    intervals = np.array([bootstrap_interval(values[:, i], rng) for i in range(len(steps))]).reshape(len(steps), 2)
    return {"steps": np.array(steps), "mean": values.mean(axis=0), "low": intervals[:, 0], "high": intervals[:, 1]}


def plot_runs(
    run_dirs: Sequence[str], output: str, title: str | None = None, max_timesteps: int | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """Plot success vs steps per method (mean and 95% bootstrap interval over seeds) into ``output``.

    Runs with the same method and env are seeds of one line; runs of several envs get one line per
    (env, method), labelled ``"<env>: <method>"``.

    :param run_dirs: directories holding ``evaluations.csv`` and ``summary.json``
    :param output: image path (its format from the extension: .png, .pdf or .svg; PNG without one)
    :param title: plot title (default: the envs' names)
    :param max_timesteps: plot evaluations up to this step only (a run trained past the budget compared)
    :return: per line (the method, or ``"<env>: <method>"`` for several envs), the plotted steps, mean, low and high
    """
    # A Figure outside pyplot: no backend is selected or changed (a notebook's stays as it is).
    from matplotlib.figure import Figure

    if not run_dirs:
        raise PlotError("No run directory given: pass the directories of python -m sb3_vds.train runs.")
    by_run: dict[tuple[str, str], list[dict[int, float]]] = defaultdict(list)
    dirs: dict[tuple[str, str], list[str]] = defaultdict(list)
    seeds: dict[tuple[str, str, object], str] = {}
    seen = set()
    for run_dir in run_dirs:
        if os.path.realpath(run_dir) in seen:
            continue  # the same run named twice (overlapping globs): one seed
        seen.add(os.path.realpath(run_dir))
        method, env, curve = read_run(run_dir)
        seed = read_summary(run_dir).get("seed")
        if seed is not None:
            if (env, method, seed) in seeds:
                raise PlotError(
                    f"{seeds[(env, method, seed)]} and {run_dir} are both seed {seed} of {method} on {env}: a line's runs "
                    "must be distinct seeds; pass one directory per seed."
                )
            seeds[(env, method, seed)] = run_dir
        if max_timesteps is not None:
            curve = {step: value for step, value in curve.items() if step <= max_timesteps}
        if curve:
            by_run[(env, method)].append(curve)
            dirs[(env, method)].append(run_dir)
    if not by_run:
        raise PlotError(
            "No run directory with evaluations"
            + (f" up to {max_timesteps} steps" if max_timesteps is not None else "")
            + ": their evaluations.csv hold no rows yet; pass runs that have evaluated (--eval-freq)."
        )
    envs = {env for env, _ in by_run}
    grouped = {(method if len(envs) == 1 else f"{env}: {method}"): curves for (env, method), curves in by_run.items()}
    for (env, method), curves in by_run.items():
        if not set.intersection(*(set(curve) for curve in curves)):
            spans = ", ".join(f"{run_dir}: {min(c)}..{max(c)}" for run_dir, c in zip(dirs[(env, method)], curves, strict=True))
            raise PlotError(
                f"The {len(curves)} runs of {method} on {env} share no evaluation step ({spans}): evaluate them at the "
                "same steps (the same --eval-freq) or plot them separately."
            )
    stats = {label: method_curves(curves) for label, curves in sorted(grouped.items())}
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    for label, line in stats.items():
        n_seeds = len(grouped[label])
        ax.plot(line["steps"], line["mean"], label=f"{label} ({n_seeds} seed{'s' if n_seeds > 1 else ''})")
        ax.fill_between(line["steps"], line["low"], line["high"], alpha=0.25)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate (uniform goals)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or ", ".join(sorted(envs)))
    fig.tight_layout()
    try:
        os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
        save_figure(fig, output, dpi=100)
    except OSError as error:
        raise PlotError(f"-o {output}: cannot write it ({error.strerror or error}): pass a writable path with -o.") from error
    except ValueError as error:
        raise PlotError(f"-o {output}: {error}; name the image .png, .pdf or .svg.") from error
    return stats


def save_figure(fig: Any, path: str, dpi: int) -> None:
    """Save the matplotlib figure ``fig`` as ``path`` in one atomic rename (a kill leaves the old file or the new
    one), in the format its extension names (matplotlib's ``savefig.format``, PNG, without one); a path that is no
    regular file (``/dev/stdout``, a pipe) is written in place.

    :param fig: the figure
    :param path: the image file
    :param dpi: its resolution
    """
    import matplotlib

    image_format = os.path.splitext(path)[1][1:].lower() or matplotlib.rcParams["savefig.format"]
    if os.path.exists(path) and not os.path.isfile(path):
        fig.savefig(path, dpi=dpi, format=image_format)
        return
    atomic_write(path, lambda file: fig.savefig(file, dpi=dpi, format=image_format), binary=True)


def render_heatmaps(run_dirs: Sequence[str], output: str, steps: Sequence[int] | None = None) -> list[str]:
    """Render the saved frontier maps of each run (all steps, or the chosen ones) next to ``output``."""
    from sb3_vds.tools.heatmaps import PANELS, render_maps

    written = []
    out_dir = os.path.splitext(output)[0] + "_heatmaps"
    for run_dir in run_dirs:
        for path in sorted(glob.glob(os.path.join(run_dir, "heatmaps", "step_*.npz"))):
            try:
                with np.load(path) as data:
                    step = int(data["step"])
                    maps = {key: data[key] for key in ("free", *PANELS) if key in data.files}
                    if len(maps) < 2 or "free" not in maps:
                        raise KeyError(f"it holds {sorted(data.files)}, not the free mask and a map of {list(PANELS)}")
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
                raise PlotError(
                    f"{path} is not a readable heatmap file ({type(error).__name__}: {error}): delete it "
                    "(train with --heatmap-freq to write new ones)."
                ) from error
            if steps and step not in steps:
                continue
            fig = render_maps(maps, f"{os.path.basename(os.path.normpath(run_dir))} at {step} steps")
            os.makedirs(out_dir, exist_ok=True)
            name = os.path.join(out_dir, f"{os.path.basename(os.path.normpath(run_dir))}_step_{step}.png")
            try:
                save_figure(fig, name, dpi=80)
            except OSError as error:
                raise PlotError(
                    f"-o {output}: cannot write {name} ({error.strerror or error}): pass a writable -o."
                ) from error
            written.append(name)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_vds.plot``."""
    parser = CommandLineParser(prog="python -m sb3_vds.plot", description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", help="run directories (with evaluations.csv and summary.json)")
    parser.add_argument("-o", "--output", default="success.png")
    parser.add_argument("--title", default=None)
    parser.add_argument("--heatmaps", action="store_true", help="also render saved frontier heatmaps")
    parser.add_argument("--steps", type=int, nargs="*", default=None, help="heatmap steps to render (default: all)")
    parser.add_argument("--debug", action="store_true", help="on bad input, show the traceback instead of one line")
    args = parser.parse_args(argv)
    try:
        plot_runs(args.run_dirs, args.output, args.title)
        print("wrote", args.output)
        written = render_heatmaps(args.run_dirs, args.output, args.steps) if args.heatmaps else []
    except (PlotError, OSError) as error:
        if args.debug:
            traceback.print_exc()
        print(f"{parser.prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    if args.heatmaps:
        if not written:
            print("no heatmaps found: train with --heatmap-freq N on a maze", file=sys.stderr)
            return 1
        for name in written:
            print("wrote", name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
