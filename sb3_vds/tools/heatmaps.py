"""Where does each curriculum put the goals? Its maps over a grid of maze goals, from the maze's start.

For a 2-D goal space (the mazes) the goals of a regular grid are scored from the maze's start s0 as the
curriculum scores candidates; cells in walls are masked:

- VDS: the paper's frontier figure, i.e. the sampling distribution p(g) proportional to f(delta), the
  ensemble's mean value and delta itself;
- MEGA and OMEGA: the log density of the achieved goals (the least dense eligible goal is chosen), the
  critic's Q(s0, g, pi(s0, g)) and where it reaches the achievability cutoff;
- uniform goals (plain HER): the critic's Q(s0, g, pi(s0, g)), what the agent expects to reach.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_vds.curricula.callback import CurriculumCallback
from sb3_vds.curricula.mega.achievability import CriticValue
from sb3_vds.curricula.mega.callback import MEGACallback
from sb3_vds.curricula.mega.curriculum import MEGACurriculum
from sb3_vds.curricula.vds.callback import VDSCallback
from sb3_vds.curricula.vds.curriculum import resolve_disagreement
from sb3_vds.curricula.vds.ensemble import QEnsemble
from sb3_vds.tools.plot import save_figure
from sb3_vds.tools.run_dir import atomic_write

#: Every map a heatmap file may hold, with its panel title, in the order the panels are drawn.
PANELS = {
    "p": "p(g)",
    "q_mean": "mean Q(s0, g)",
    "delta": "disagreement",
    "log_density": "log density of achieved goals",
    "q": "Q(s0, g, pi(s0, g))",
    "eligible": "Q at or above the cutoff",
}


def goal_grid(maze: Any, resolution: int = 65) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The free goals of a ``resolution x resolution`` grid over ``[-1, 1]^2``, each with the maze's start.

    :param maze: the unwrapped :class:`~sb3_vds.MazeEnv`
    :param resolution: grid points per axis
    :return: observations (one row per free grid goal: s0 with that goal) and the grid's ``free`` mask
        ``(resolution, resolution)``, rows along p0 and columns along p1 (the layout's orientation)
    """
    coords = np.linspace(-1 + 1 / resolution, 1 - 1 / resolution, resolution)
    p0, p1 = np.meshgrid(coords, coords, indexing="ij")
    goals = np.stack([p0.ravel(), p1.ravel()], axis=1).astype(np.float32)
    free = maze.is_free(goals)
    start = np.repeat(maze.start_position.astype(np.float32)[None], int(free.sum()), axis=0)
    observations = {"observation": start, "achieved_goal": start.copy(), "desired_goal": goals[free]}
    return observations, free.reshape(resolution, resolution)


def _as_maps(free: np.ndarray, **values: np.ndarray) -> dict[str, np.ndarray]:
    """Values of the free cells as maps (NaN in walls), with the ``free`` mask.

    :param free: the grid's free mask
    :param values: per map, one value per free cell (in :func:`goal_grid`'s order)
    :return: the maps and ``free``
    """
    maps = {"free": free}
    for key, value in values.items():
        grid = np.full(free.shape, np.nan)
        grid[free] = np.asarray(value, dtype=np.float64).reshape(-1)
        maps[key] = grid
    return maps


def goal_grid_maps(ensemble: QEnsemble, maze: Any, disagreement: Any = "std", resolution: int = 65) -> dict[str, np.ndarray]:
    """VDS: evaluate the ensemble from the maze's start over a ``resolution x resolution`` grid of goals.

    :param ensemble: the trained value ensemble (with its policy)
    :param maze: the unwrapped :class:`~sb3_vds.MazeEnv`
    :param disagreement: f, as for :class:`~sb3_vds.VDSCallback`
    :param resolution: grid points per axis over ``[-1, 1]``
    :return: ``p``, ``q_mean``, ``delta`` (NaN in walls) and the ``free`` mask, each ``(resolution, resolution)``
    """
    observations, free = goal_grid(maze, resolution)
    q = ensemble.clipped_values(observations)
    delta = q.std(dim=0, correction=0)
    weights = resolve_disagreement(disagreement)(delta).cpu().numpy().astype(np.float64)
    total = weights.sum()
    p = weights / total if total > 0 else np.full(len(weights), 1.0 / len(weights))
    return _as_maps(free, p=p, q_mean=q.mean(dim=0).cpu().numpy(), delta=delta.cpu().numpy())


def density_maps(curriculum: MEGACurriculum, maze: Any, resolution: int = 65) -> dict[str, np.ndarray]:
    """MEGA and OMEGA: the achieved goals' log density, Q and the cutoff over the grid, as the curriculum scores
    candidates (the same density, critic and cutoff; nothing is recorded in the cutoff schedule).

    :param curriculum: the run's :class:`~sb3_vds.curricula.mega.curriculum.MEGACurriculum`, its density fitted
    :param maze: the unwrapped :class:`~sb3_vds.MazeEnv`
    :param resolution: grid points per axis over ``[-1, 1]``
    :return: ``log_density``, ``q`` (the env's convention), ``eligible`` (1 where Q reaches the cutoff, else
        0; NaN in walls) and the ``free`` mask
    """
    observations, free = goal_grid(maze, resolution)
    candidates = observations["desired_goal"][None]
    q = curriculum.q_values({key: value[:1] for key, value in observations.items()}, candidates)
    log_density = curriculum.density.log_density(candidates.astype(np.float64))
    eligible = (curriculum.cutoff_units(q) >= curriculum.cutoff.cutoff).astype(np.float64)
    return _as_maps(free, log_density=log_density, q=q, eligible=eligible)


def critic_maps(policy: Any, maze: Any, resolution: int = 65) -> dict[str, np.ndarray]:
    """Uniform goals (plain HER): the critic's Q(s0, g, pi(s0, g)) over the grid (:class:`~sb3_vds.CriticValue`).

    :param policy: the model's policy
    :param maze: the unwrapped :class:`~sb3_vds.MazeEnv`
    :param resolution: grid points per axis over ``[-1, 1]``
    :return: ``q`` (NaN in walls) and the ``free`` mask
    """
    observations, free = goal_grid(maze, resolution)
    return _as_maps(free, q=CriticValue(policy)(observations))


def render_maps(maps: dict[str, np.ndarray], title: str = "") -> Any:
    """A matplotlib figure with the maps side by side (walls grey), in the order of :data:`PANELS`.

    :param maps: output of :func:`goal_grid_maps`, :func:`density_maps` or :func:`critic_maps`
    :param title: figure title (e.g. the env and step)
    :return: the figure
    """
    # A Figure outside pyplot: no backend is selected or changed (a notebook's stays as it is).
    from matplotlib.figure import Figure

    panels = [(key, label) for key, label in PANELS.items() if key in maps]
    fig = Figure(figsize=(3.7 * len(panels), 3.6))
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (key, label) in zip(axes, panels, strict=True):
        ax.imshow(~maps["free"], cmap="Greys", vmin=0, vmax=3, extent=(-1, 1, 1, -1))
        # A KDE's log density plunges far from its data: the colours span its upper 90% of free cells.
        low = float(np.nanpercentile(maps[key], 10)) if key == "log_density" and np.isfinite(maps[key]).any() else None
        image = ax.imshow(maps[key], extent=(-1, 1, 1, -1), cmap="viridis", vmin=low)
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
    """Store the maps of one step as ``.npz`` (what ``python -m sb3_vds.plot --heatmaps`` renders), atomically:
    a run killed meanwhile leaves the previous files whole."""
    atomic_write(path, lambda file: np.savez_compressed(file, step=np.array(step), **maps), binary=True)  # type: ignore[arg-type]


class HeatmapCallback(BaseCallback):
    """Every ``freq`` env steps, snapshot the goal maps of a run on a maze, for any curriculum.

    Saves ``step_<N>.npz`` and ``step_<N>.png`` in ``out_dir`` and logs the figure to TensorBoard as
    ``<curriculum>/frontier`` (``vds``, ``mega`` or ``uniform``; needs matplotlib: ``pip install 'sb3_vds[extra]'``).
    The first snapshot waits for the curriculum's parts: VDS's ensemble, MEGA's first density fit.

    :param curriculum_callback: the run's :class:`~sb3_vds.VDSCallback` or :class:`~sb3_vds.MEGACallback` (OMEGA
        too); None for uniform goals (the model's critic is mapped)
    :param maze: the unwrapped maze (its start is s0)
    :param out_dir: output directory
    :param freq: env steps between snapshots
    """

    def __init__(self, curriculum_callback: CurriculumCallback | None, maze: Any, out_dir: str, freq: int) -> None:
        super().__init__()
        if curriculum_callback is not None and not isinstance(curriculum_callback, (VDSCallback, MEGACallback)):
            raise TypeError(
                f"HeatmapCallback maps a VDSCallback's or a MEGACallback's goals (None: uniform goals), got "
                f"{type(curriculum_callback).__name__}."
            )
        self.curriculum_callback = curriculum_callback
        self.maze = maze
        self.out_dir = out_dir
        self.freq = freq
        self._next = freq
        self.tag = f"{curriculum_callback.LOG_PREFIX if curriculum_callback is not None else 'uniform'}/frontier"

    def _on_training_start(self) -> None:
        self._next = (self.model.num_timesteps // self.freq + 1) * self.freq

    def maps(self) -> dict[str, np.ndarray] | None:
        """The curriculum's maps now.

        :return: the maps (:func:`goal_grid_maps`, :func:`density_maps` or :func:`critic_maps`), or None while
            the curriculum's parts are not ready
        """
        curriculum = self.curriculum_callback
        if isinstance(curriculum, VDSCallback):
            ensemble = curriculum.ensemble
            return None if ensemble is None else goal_grid_maps(ensemble, self.maze, curriculum.disagreement)
        if isinstance(curriculum, MEGACallback):
            mega = curriculum.curriculum
            return density_maps(mega, self.maze) if mega is not None and curriculum.density.fitted else None
        return critic_maps(self.model.policy, self.maze)

    def _on_step(self) -> bool:
        step = self.model.num_timesteps
        if step >= self._next:
            maps = self.maps()
            if maps is not None:
                # The next multiple of freq: one snapshot, not one per step, after waiting for the parts.
                self._next = (step // self.freq + 1) * self.freq
                self.save(step, maps)
        return True

    def save(self, step: int, maps: dict[str, np.ndarray]) -> None:
        """Save ``maps`` as ``step_<step>.npz`` and ``.png`` and log the figure.

        :param step: the env step the maps are of
        :param maps: output of :meth:`maps`
        """
        from stable_baselines3.common.logger import Image

        os.makedirs(self.out_dir, exist_ok=True)
        save_maps(os.path.join(self.out_dir, f"step_{step}.npz"), maps, step)
        fig = render_maps(maps, f"{self.maze.maze_name} at {step} steps")
        png = os.path.join(self.out_dir, f"step_{step}.png")
        save_figure(fig, png, dpi=80)
        self.logger.record(self.tag, Image(figure_to_array(fig), "HWC"), exclude=("stdout", "log", "json", "csv"))
