"""sb3_vds: goal curricula for Stable-Baselines3 + HER: Value Disagreement Sampling (VDS), MEGA and OMEGA.

What users construct is here; everything else is importable from its module (``sb3_vds.curricula``,
``sb3_vds.envs``, ``sb3_vds.her``, ``sb3_vds.common``; the run tooling in ``sb3_vds.tools``).
"""

import multiprocessing.forkserver
import os

from sb3_vds import _quiet_import  # noqa: F401  (first: gymnasium-robotics imported without its notice)
from sb3_vds._deprecation import module_getattr
from sb3_vds.curricula.mega.callback import MEGACallback
from sb3_vds.curricula.vds.callback import VDSCallback
from sb3_vds.curricula.wrapper import VecGoalCurriculum
from sb3_vds.envs import register_envs
from sb3_vds.envs.goal_sources import CurriculumGoalWrapper
from sb3_vds.her.policies import HerSACPolicy, HerTD3Policy
from sb3_vds.her.presets import her_kwargs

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

__getattr__ = module_getattr(__name__)

__all__ = [
    "CurriculumGoalWrapper",
    "HerSACPolicy",
    "HerTD3Policy",
    "MEGACallback",
    "VDSCallback",
    "VecGoalCurriculum",
    "__version__",
    "her_kwargs",
]
