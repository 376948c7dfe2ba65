"""Does disagreement find the frontier? p(g), mean Q and disagreement over a grid of maze goals.

For a 2-D goal space (the mazes) the ensemble is evaluated at (s0, g, pi(s0, g)) for goals on a regular
grid; cells in walls are masked. The three maps are what the paper's frontier figure shows: the sampling
distribution p(g) proportional to f(delta), the ensemble's mean value, and delta itself.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_vds.ensemble import QEnsemble
from sb3_vds.selectors import resolve_disagreement


def goal_grid_maps(ensemble: QEnsemble, maze: Any, disagreement: Any = "std", resolution: int = 65) -> dict[str, np.ndarray]:
    """Evaluate the ensemble from the maze's start over a ``resolution x resolution`` grid of goals.

    :param ensemble: the trained value ensemble (with its policy)
    :param maze: the unwrapped :class:`~sb3_vds.MazeEnv`
    :param disagreement: f, as for :class:`~sb3_vds.VDSCallback`
    :param resolution: grid points per axis over ``[-1, 1]``
    :return: ``p``, ``q_mean``, ``delta`` (NaN in walls) and the ``free`` mask, each ``(resolution, resolution)``
        with rows along p0 and columns along p1 (the layout's orientation)
    """
    coords = np.linspace(-1 + 1 / resolution, 1 - 1 / resolution, resolution)
    p0, p1 = np.meshgrid(coords, coords, indexing="ij")
    goals = np.stack([p0.ravel(), p1.ravel()], axis=1).astype(np.float32)
    free = maze.is_free(goals)
    start = maze.start_position.astype(np.float32)
    obs = {
        "observation": np.repeat(start[None], len(goals), axis=0),
        "achieved_goal": np.repeat(start[None], len(goals), axis=0),
        "desired_goal": goals,
    }
    q = ensemble.clipped_values(obs)
    delta = q.std(dim=0, correction=0)
    weights = resolve_disagreement(disagreement)(delta).cpu().numpy().astype(np.float64)
    weights = np.where(free, weights, 0.0)
    total = weights.sum()
    p = weights / total if total > 0 else free / free.sum()

    def as_map(values: np.ndarray) -> np.ndarray:
        return np.where(free, values, np.nan).reshape(resolution, resolution)

    return {
        "p": as_map(p),
        "q_mean": as_map(q.mean(dim=0).cpu().numpy()),
        "delta": as_map(delta.cpu().numpy()),
        "free": free.reshape(resolution, resolution),
    }


def render_maps(maps: dict[str, np.ndarray], title: str = "") -> Any:
    """A matplotlib figure with the three maps side by side (walls grey).

    :param maps: output of :func:`goal_grid_maps`
    :param title: figure title (e.g. the env and step)
    :return: the figure
    """
    # A Figure outside pyplot: no backend is selected or changed (a notebook's stays as it is).
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.6))
    axes = fig.subplots(1, 3)
    for ax, (key, label) in zip(axes, (("p", "p(g)"), ("q_mean", "mean Q(s0, g)"), ("delta", "disagreement")), strict=True):
        ax.imshow(~maps["free"], cmap="Greys", vmin=0, vmax=3, extent=(-1, 1, 1, -1))
        image = ax.imshow(maps[key], extent=(-1, 1, 1, -1), cmap="viridis")
        ax.set_title(label)
        ax.set_xlabel("p1")
        ax.set_ylabel("p0")
        fig.colorbar(image, ax=ax, fraction=0.046)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_to_array(fig: Any) -> np.ndarray:
    """RGB ``(H, W, 3)`` uint8 array of a matplotlib figure (for TensorBoard images)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def save_maps(path: str, maps: dict[str, np.ndarray], step: int) -> None:
    """Store the maps of one step as ``.npz`` (what ``python -m sb3_vds.plot --heatmaps`` renders)."""
    np.savez_compressed(path, step=np.array(step), **maps)  # type: ignore[arg-type]


class HeatmapCallback(BaseCallback):
    """Every ``freq`` env steps, snapshot the frontier maps of a VDS run on a maze.

    Saves ``step_<N>.npz`` and ``step_<N>.png`` in ``out_dir`` and logs the figure to TensorBoard as
    ``vds/frontier`` (needs matplotlib: ``pip install 'sb3_vds[extra]'``).

    :param vds_callback: the run's :class:`~sb3_vds.VDSCallback`
    :param maze: the unwrapped maze (its start is s0)
    :param out_dir: output directory
    :param freq: env steps between snapshots
    """

    def __init__(self, vds_callback: Any, maze: Any, out_dir: str, freq: int) -> None:
        super().__init__()
        self.vds_callback = vds_callback
        self.maze = maze
        self.out_dir = out_dir
        self.freq = freq
        self._next = freq

    def _on_training_start(self) -> None:
        self._next = (self.model.num_timesteps // self.freq + 1) * self.freq

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next and self.vds_callback.ensemble is not None:
            self._next += self.freq
            self.snapshot(self.model.num_timesteps)
        return True

    def snapshot(self, step: int) -> dict[str, np.ndarray]:
        """Compute, save and log the maps now."""
        from stable_baselines3.common.logger import Image

        maps = goal_grid_maps(self.vds_callback.ensemble, self.maze, self.vds_callback.disagreement)
        os.makedirs(self.out_dir, exist_ok=True)
        save_maps(os.path.join(self.out_dir, f"step_{step}.npz"), maps, step)
        fig = render_maps(maps, f"{self.maze.maze_name} at {step} steps")
        fig.savefig(os.path.join(self.out_dir, f"step_{step}.png"), dpi=80)
        self.logger.record("vds/frontier", Image(figure_to_array(fig), "HWC"), exclude=("stdout", "log", "json", "csv"))
        return maps
