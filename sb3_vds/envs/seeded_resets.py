"""``SeededResets``: the same episodes from the same seed, for envs whose unseeded resets draw OS entropy.

Gymnasium's convention: ``reset(seed=s)`` seeds the env's generator once, and every later ``reset()`` goes on
drawing from it, so a seeded run repeats. panda-gym 3.0.7 breaks it for every task: ``RobotTaskEnv.reset``
runs ``self.task.np_random, seed = seeding.np_random(seed)`` at every reset, so a reset without a seed (SB3's
auto-resets, an evaluation's episodes) reseeds the task from OS entropy, and the object placements and goals
after the first episode differ from run to run whatever the seed (panda-gym issue #94). :class:`SeededResets`
passes each such reset a seed drawn from the env's own ``np_random``, which restores the convention from
outside the env.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

#: The package whose envs reseed at every unseeded reset.
_RESEEDING_PACKAGE = "panda_gym"


def reseeds_every_reset(env: gym.Env) -> bool:
    """Whether ``env`` reseeds its randomness from OS entropy at every reset without a seed (panda-gym's envs).

    :param env: an environment, wrapped or not
    :return: True where :class:`SeededResets` is needed for a seeded run to repeat
    """
    return _in_reseeding_package(type(env.unwrapped).__module__)


class SeededResets(gym.Wrapper):
    """Give every reset without a seed one drawn from the env's own ``np_random``.

    ``reset(seed=s)`` is passed on as it is (the same first episode as without the wrapper), and seeds the
    env's ``np_random``; each following ``reset()`` gets a seed drawn from it, and so seeds it again. The seeds
    thus follow from the first one, and a run that saves and restores the envs' ``np_random`` (as
    :func:`~sb3_vds.common.random_state.get_random_state` does, so a resumed CLI run) goes on with the same stream. SB3's
    ``make_vec_env(..., seed=s)`` seeds each env's first reset, so with this wrapper every episode of a run
    follows from its seed::

        make_vec_env("PandaPush-v3", n_envs=2, seed=0, wrapper_class=SeededResets)

    Under ``SubprocVecEnv``, put it beneath :class:`~sb3_vds.CurriculumGoalWrapper`:
    ``wrapper_class=lambda env: CurriculumGoalWrapper(SeededResets(env))``.

    :param env: the environment (:func:`reseeds_every_reset` tells where it is needed; elsewhere it only
        replaces the env's stream by another seeded one)
    """

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset with ``seed``, or with a seed drawn from the env's ``np_random``.

        :param seed: a seed, as ``gym.Env.reset`` takes it
        :param options: passed on
        :return: the env's observation and info
        """
        if seed is None:
            # Never seeded: gymnasium makes np_random from OS entropy, so the env is as random as without this.
            seed = int(self.env.np_random.integers(2**31))
        return self.env.reset(seed=seed, options=options)


def seed_resets_where_needed(env: gym.Env) -> gym.Env:
    """``wrapper_class`` for ``make_vec_env``: :class:`SeededResets` around the envs that need it, others as they are.

    :param env: the environment
    :return: ``SeededResets(env)`` where :func:`reseeds_every_reset`, else ``env``
    """
    return SeededResets(env) if reseeds_every_reset(env) else env


def warn_unless_seeded(venv: VecEnv, stacklevel: int = 2) -> None:
    """Warn, in this process, if an env of ``venv`` reseeds at every unseeded reset without :class:`SeededResets`.

    Every wrapper of the env counts, wherever it sits (SB3's ``env_is_wrapped``), so that an env built in a
    ``SubprocVecEnv`` worker is judged here, where its user sees the warning.

    :param venv: the vec env (not a ``VecEnvWrapper``: the envs' own container)
    :param stacklevel: as ``warnings.warn`` takes it, counted from the caller of this function
    """
    if isinstance(venv, DummyVecEnv):
        reseeds = [reseeds_every_reset(env) for env in venv.envs]
    else:
        # An env in another process: its registration names its class (one built without gym.make is not seen).
        entry_points = [getattr(spec, "entry_point", None) for spec in venv.get_attr("spec")]
        reseeds = [_in_reseeding_package(_entry_module(entry_point)) for entry_point in entry_points]
    if any(needs and not wrapped for needs, wrapped in zip(reseeds, venv.env_is_wrapped(SeededResets), strict=True)):
        warnings.warn(
            "panda-gym's envs reseed from OS entropy at every reset without a seed, so the episodes after the first "
            "differ from run to run whatever the seed: wrap each env, for training and evaluation, in "
            "sb3_vds.envs.seeded_resets.SeededResets (make_vec_env(..., seed=s, wrapper_class=SeededResets)).",
            UserWarning,
            stacklevel=stacklevel + 1,
        )


def _in_reseeding_package(module: str) -> bool:
    """Whether ``module`` is panda-gym or one of its submodules."""
    return module == _RESEEDING_PACKAGE or module.startswith(f"{_RESEEDING_PACKAGE}.")


def _entry_module(entry_point: Any) -> str:
    """The module of a registered entry point (``"module:Class"`` or the class itself); "" for none."""
    if isinstance(entry_point, str):
        return entry_point.split(":")[0]
    return str(getattr(entry_point, "__module__", ""))
