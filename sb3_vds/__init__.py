"""sb3_vds: Value Disagreement Sampling (VDS), an automatic goal curriculum for Stable-Baselines3 + HER."""

import multiprocessing.forkserver
import os

from sb3_vds import _quiet_import  # noqa: F401  (first: gymnasium-robotics imported without its notice)
from sb3_vds._deprecation import module_getattr
from sb3_vds.buffers import grow_replay_buffer, sample_ensemble_batch
from sb3_vds.callback import VDSCallback
from sb3_vds.curriculum_callback import CurriculumCallback
from sb3_vds.density import GaussianKDE
from sb3_vds.ensemble import BatchedMLP, QEnsemble
from sb3_vds.envs import MazeEnv, register_envs
from sb3_vds.evaluation import evaluate_success
from sb3_vds.goal_sources import CurriculumGoalWrapper, GoalSource
from sb3_vds.mega import CriticValue, CutoffSchedule, MinimumDensitySelector, OmegaSelector, omega_alpha
from sb3_vds.mega_callback import MEGACallback
from sb3_vds.naming import Method, format_method, parse_method
from sb3_vds.policies import HerSACPolicy, HerTD3Policy
from sb3_vds.presets import (
    ENSEMBLE_PRESETS,
    PAPER_ENSEMBLE_KWARGS,
    her_kwargs,
    her_original_kwargs,
    her_paper_kwargs,
    paper_n_envs,
)
from sb3_vds.random_state import get_random_state, set_random_state
from sb3_vds.replay_goals import DesiredGoalRecord, ReplayGoalProposer
from sb3_vds.seeded_resets import SeededResets, seed_resets_where_needed
from sb3_vds.selectors import DISAGREEMENT_FUNCTIONS, GoalSelector, UniformGoalSelector, ValueDisagreementSelector
from sb3_vds.wrapper import VecGoalCurriculum, find_curriculum

register_envs()


def _preload_in_forkserver() -> None:
    # SB3's SubprocVecEnv starts workers from a forkserver, which does not import sb3_vds: preloading it
    # there makes make_vec_env("MazeA-v0", vec_env_cls=SubprocVecEnv) work as with DummyVecEnv (and, since
    # sb3_vds imports gymnasium_robotics, the Fetch and Hand ids too). Effective until the forkserver starts.
    forkserver = getattr(multiprocessing.forkserver, "_forkserver", None)
    preload = list(getattr(forkserver, "_preload_modules", ["__main__"]))
    if __name__ not in preload:
        multiprocessing.forkserver.set_forkserver_preload([*preload, __name__])


_preload_in_forkserver()

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__getattr__ = module_getattr(__name__, ("GoalSampler", "UniformGoalSampler", "ValueDisagreementSampler", "PAPER_VDS_KWARGS"))

__all__ = [
    "DISAGREEMENT_FUNCTIONS",
    "ENSEMBLE_PRESETS",
    "PAPER_ENSEMBLE_KWARGS",
    "BatchedMLP",
    "CriticValue",
    "CurriculumCallback",
    "CurriculumGoalWrapper",
    "CutoffSchedule",
    "DesiredGoalRecord",
    "GaussianKDE",
    "GoalSelector",
    "GoalSource",
    "HerSACPolicy",
    "HerTD3Policy",
    "MEGACallback",
    "MazeEnv",
    "Method",
    "MinimumDensitySelector",
    "OmegaSelector",
    "QEnsemble",
    "ReplayGoalProposer",
    "SeededResets",
    "UniformGoalSelector",
    "VDSCallback",
    "ValueDisagreementSelector",
    "VecGoalCurriculum",
    "__version__",
    "evaluate_success",
    "find_curriculum",
    "format_method",
    "get_random_state",
    "grow_replay_buffer",
    "her_kwargs",
    "her_original_kwargs",
    "her_paper_kwargs",
    "omega_alpha",
    "paper_n_envs",
    "parse_method",
    "register_envs",
    "sample_ensemble_batch",
    "seed_resets_where_needed",
    "set_random_state",
]
