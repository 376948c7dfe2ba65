"""Goal-conditioned environments shipped with sb3_vds, registered with gymnasium at import."""

import gymnasium as gym

from sb3_vds.envs.layouts import MAZE_LAYOUTS
from sb3_vds.envs.maze import MazeEnv

#: Steps per episode of the paper's mazes (Appendix C).
MAZE_EPISODE_STEPS = 50


def register_envs() -> None:
    """Register ``MazeA-v0``, ``MazeB-v0`` and ``MazeC-v0`` (idempotent)."""
    for name in MAZE_LAYOUTS:
        env_id = f"{name}-v0"
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="sb3_vds.envs.maze:MazeEnv",
                kwargs={"maze_name": name},
                max_episode_steps=MAZE_EPISODE_STEPS,
            )


__all__ = ["MAZE_EPISODE_STEPS", "MAZE_LAYOUTS", "MazeEnv", "register_envs"]
