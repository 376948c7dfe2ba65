"""Deprecated module: goal *selection* lives in :mod:`sb3_vds.selectors` (removed in 0.6)."""

from sb3_vds._deprecation import module_getattr
from sb3_vds.selectors import DISAGREEMENT_FUNCTIONS, ObsDict, resolve_disagreement

__all__ = ["DISAGREEMENT_FUNCTIONS", "ObsDict", "resolve_disagreement"]

__getattr__ = module_getattr(__name__, ("GoalSampler", "UniformGoalSampler", "ValueDisagreementSampler"))
