"""Plots: ``python -m sb3_vds.plot RUN_DIRS... -o out.png [--heatmaps]``.

Success rate on uniform evaluation goals against env steps, one line per method and env: the mean over
seeds with a 95% bootstrap interval (runs of one method on one env are its seeds). Run directories are
those of ``python -m sb3_vds.train`` (or of the benchmark results), each with ``evaluations.csv`` and
``summary.json``. With ``--heatmaps``, the frontier maps saved by ``--heatmap-freq``
(``heatmaps/step_<N>.npz``) are rendered too.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import sys
from collections import defaultdict
from collections.abc import Sequence

import numpy as np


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


def read_run(run_dir: str) -> tuple[str, str, dict[int, float]]:
    """Method, env and ``{timesteps: success_rate}`` of one run directory."""
    with open(os.path.join(run_dir, "summary.json")) as file:
        summary = json.load(file)
    curve: dict[int, float] = {}
    with open(os.path.join(run_dir, "evaluations.csv"), newline="") as file:
        for row in csv.DictReader(file):
            curve[int(row["timesteps"])] = float(row["success_rate"])
    return summary["method"], summary["env"], curve


def method_curves(curves: list[dict[int, float]], seed: int = 0) -> dict[str, np.ndarray]:
    """Mean and bootstrap interval over seeds at the steps every seed has."""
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
    :param output: image path
    :param title: plot title (default: the envs' names)
    :param max_timesteps: plot evaluations up to this step only (a run trained past the budget compared)
    :return: per line (the method, or ``"<env>: <method>"`` for several envs), the plotted steps, mean, low and high
    """
    # A Figure outside pyplot: no backend is selected or changed (a notebook's stays as it is).
    from matplotlib.figure import Figure

    by_run: dict[tuple[str, str], list[dict[int, float]]] = defaultdict(list)
    for run_dir in run_dirs:
        method, env, curve = read_run(run_dir)
        if max_timesteps is not None:
            curve = {step: value for step, value in curve.items() if step <= max_timesteps}
        if curve:
            by_run[(env, method)].append(curve)
    if not by_run:
        raise ValueError("No run directory with evaluations: pass directories holding evaluations.csv and summary.json.")
    envs = {env for env, _ in by_run}
    grouped = {(method if len(envs) == 1 else f"{env}: {method}"): curves for (env, method), curves in by_run.items()}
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
    os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
    fig.savefig(output, dpi=100)
    return stats


def render_heatmaps(run_dirs: Sequence[str], output: str, steps: Sequence[int] | None = None) -> list[str]:
    """Render the saved frontier maps of each run (all steps, or the chosen ones) next to ``output``."""
    from sb3_vds.heatmaps import render_maps

    written = []
    out_dir = os.path.splitext(output)[0] + "_heatmaps"
    for run_dir in run_dirs:
        for path in sorted(glob.glob(os.path.join(run_dir, "heatmaps", "step_*.npz"))):
            data = np.load(path)
            step = int(data["step"])
            if steps and step not in steps:
                continue
            maps = {key: data[key] for key in ("p", "q_mean", "delta", "free")}
            fig = render_maps(maps, f"{os.path.basename(os.path.normpath(run_dir))} at {step} steps")
            os.makedirs(out_dir, exist_ok=True)
            name = os.path.join(out_dir, f"{os.path.basename(os.path.normpath(run_dir))}_step_{step}.png")
            fig.savefig(name, dpi=80)
            written.append(name)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_vds.plot``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_vds.plot", description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", help="run directories (with evaluations.csv and summary.json)")
    parser.add_argument("-o", "--output", default="success.png")
    parser.add_argument("--title", default=None)
    parser.add_argument("--heatmaps", action="store_true", help="also render saved frontier heatmaps")
    parser.add_argument("--steps", type=int, nargs="*", default=None, help="heatmap steps to render (default: all)")
    args = parser.parse_args(argv)
    plot_runs(args.run_dirs, args.output, args.title)
    print("wrote", args.output)
    if args.heatmaps:
        written = render_heatmaps(args.run_dirs, args.output, args.steps)
        if not written:
            print("no heatmaps found: train with --heatmap-freq N on a maze with --sampler vds", file=sys.stderr)
            return 1
        for name in written:
            print("wrote", name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
