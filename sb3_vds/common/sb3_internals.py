"""The private attributes of Stable-Baselines3 that sb3_vds reads, in one place, each behind a function.

SB3 offers no public access to these; they are stable across its 2.x releases up to the one sb3_vds is tested with
(``TESTED_SB3``, the pin of ``constraints.txt``). :func:`check_sb3_version` warns once where another minor version
is installed; ``tests/test_sb3_internals.py`` checks each function against SB3 itself.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import stable_baselines3
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

#: The SB3 release (major, minor) whose private attributes these functions read as tested.
TESTED_SB3 = (2, 9)
_warned = False


def check_sb3_version(version: str | None = None) -> bool:
    """Whether SB3's major and minor version are :data:`TESTED_SB3`; warns once if not.

    :param version: a version string (default: the installed SB3's)
    :return: True for the tested release
    """
    global _warned
    version = stable_baselines3.__version__ if version is None else version
    parts = tuple(int(part) for part in version.split(".")[:2] if part.isdigit())
    if parts == TESTED_SB3:
        return True
    if not _warned:
        warnings.warn(
            f"sb3_vds reads private attributes of stable-baselines3 as {TESTED_SB3[0]}.{TESTED_SB3[1]} has them; this is "
            f"{version}: install the versions of sb3_vds's constraints.txt if training misbehaves.",
            UserWarning,
            stacklevel=2,
        )
        _warned = True
    return False


def last_observations(model: OffPolicyAlgorithm) -> tuple[Any, Any]:
    """The observation the policy acts on next (``model._last_obs``) and, under ``VecNormalize``, the original one
    that goes into the replay buffer (``model._last_original_obs``, None otherwise)."""
    return model._last_obs, model._last_original_obs


def gradient_steps_done(model: OffPolicyAlgorithm) -> int:
    """The model's gradient steps so far (``model._n_updates``)."""
    return int(model._n_updates)


def vec_normalize_env(model: OffPolicyAlgorithm) -> VecNormalize | None:
    """The model's ``VecNormalize`` wrapper, if any (``model._vec_normalize_env``)."""
    return model._vec_normalize_env


def real_samples(
    buffer: HerReplayBuffer, batch_indices: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None
) -> Callable[[], DictReplayBufferSamples]:
    """A function that gathers the real (not relabelled) transitions at ``batch_indices``, ``env_indices`` of a
    ``HerReplayBuffer`` (``_get_real_samples``), or a RuntimeError naming the fix where SB3 lacks it."""
    if not hasattr(buffer, "_get_real_samples"):
        raise RuntimeError(
            "This stable-baselines3 release has no HerReplayBuffer._get_real_samples (private API that sb3_vds uses "
            "for real-only ensemble batches): install the versions of constraints.txt, or pass relabel=True."
        )
    return lambda: buffer._get_real_samples(batch_indices, env_indices, env)


def dict_samples(buffer: DictReplayBuffer, batch_indices: np.ndarray, env: VecNormalize | None) -> DictReplayBufferSamples:
    """The transitions at ``batch_indices`` of a ``DictReplayBuffer`` (``_get_samples``, which draws the env index)."""
    return buffer._get_samples(batch_indices, env=env)


def current_episode_starts(buffer: Any) -> np.ndarray | None:
    """Where each env's episode under way began in a ``HerReplayBuffer`` (``_current_ep_start``), else None."""
    value = getattr(buffer, "_current_ep_start", None)
    return value if isinstance(value, np.ndarray) else None
