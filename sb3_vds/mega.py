"""Deprecated module path: :mod:`sb3_vds.curricula.mega.achievability` (this one is removed in 0.7)."""

import sys

from sb3_vds._deprecation import moved_module

sys.modules[__name__] = moved_module(__name__, "sb3_vds.curricula.mega.achievability")
