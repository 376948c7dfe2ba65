"""sb3_vds: Value Disagreement Sampling (VDS), an automatic goal curriculum for Stable-Baselines3 + HER."""

import os

from sb3_vds.envs import MazeEnv, register_envs

register_envs()

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["MazeEnv", "__version__", "register_envs"]
