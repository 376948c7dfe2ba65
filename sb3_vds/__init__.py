"""sb3_vds: Value Disagreement Sampling (VDS), an automatic goal curriculum for Stable-Baselines3 + HER."""

import os

from sb3_vds.buffers import sample_ensemble_batch
from sb3_vds.callback import PAPER_VDS_KWARGS, VDSCallback
from sb3_vds.ensemble import BatchedMLP, QEnsemble
from sb3_vds.envs import MazeEnv, register_envs
from sb3_vds.goal_sources import CurriculumGoalWrapper, GoalSource
from sb3_vds.samplers import DISAGREEMENT_FUNCTIONS, GoalSampler, UniformGoalSampler, ValueDisagreementSampler
from sb3_vds.wrapper import VecGoalCurriculum

register_envs()

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = [
    "DISAGREEMENT_FUNCTIONS",
    "PAPER_VDS_KWARGS",
    "BatchedMLP",
    "CurriculumGoalWrapper",
    "GoalSampler",
    "GoalSource",
    "MazeEnv",
    "QEnsemble",
    "UniformGoalSampler",
    "VDSCallback",
    "ValueDisagreementSampler",
    "VecGoalCurriculum",
    "__version__",
    "register_envs",
    "sample_ensemble_batch",
]
