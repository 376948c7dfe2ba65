"""``SeededResets``: the same episodes from the same seed, for envs whose unseeded resets draw OS entropy.

Gymnasium's convention: ``reset(seed=s)`` seeds the env's generator once, and every later ``reset()`` goes on
drawing from it, so a seeded run repeats. panda-gym 3.0.7 breaks it: ``RobotTaskEnv.reset`` runs
``self.task.np_random, seed = seeding.np_random(seed)`` at every reset, so a reset without a seed (SB3's
auto-resets, an evaluation's episodes) reseeds the task from OS entropy, and the object placements and goals
after the first episode differ from run to run whatever the seed (panda-gym issue #94, open for Push,
PickAndPlace, Stack and Flip). :class:`SeededResets` passes each such reset a seed drawn from a generator seeded
by the last seed given, which restores the convention from outside the env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


def reseeds_every_reset(env: gym.Env) -> bool:
    """Whether ``env`` reseeds its randomness from OS entropy at every reset without a seed (panda-gym's envs).

    :param env: an environment, wrapped or not
    :return: True where :class:`SeededResets` is needed for a seeded run to repeat
    """
    return type(env.unwrapped).__module__.startswith("panda_gym.")


class SeededResets(gym.Wrapper):
    """Give every reset without a seed one drawn from a generator that the last given seed seeded.

    ``reset(seed=s)`` is passed on as it is (the same first episode as without the wrapper) and seeds the
    wrapper's generator; each following ``reset()`` gets the next seed of that generator. Until a seed is given,
    resets are passed on unseeded (the env's own behaviour). SB3's ``make_vec_env(..., seed=s)`` seeds each
    env's first reset, so with this wrapper every episode of a run follows from its seed::

        make_vec_env("PandaPush-v3", n_envs=2, seed=0, wrapper_class=SeededResets)

    :param env: the environment (:func:`reseeds_every_reset` tells where it is needed; elsewhere it only
        replaces the env's stream by another seeded one)
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset with ``seed``, or with the next seed of the generator the last seed started.

        :param seed: a seed, as ``gym.Env.reset`` takes it
        :param options: passed on
        :return: the env's observation and info
        """
        if seed is not None:
            # A stream of its own, derived from the seed (the env's first reset uses the seed itself).
            self._rng = np.random.default_rng([seed, 0x5345])
        elif self._rng is not None:
            seed = int(self._rng.integers(2**31))
        return self.env.reset(seed=seed, options=options)


def seed_resets_where_needed(env: gym.Env) -> gym.Env:
    """``wrapper_class`` for ``make_vec_env``: :class:`SeededResets` around the envs that need it, others as they are.

    :param env: the environment
    :return: ``SeededResets(env)`` where :func:`reseeds_every_reset`, else ``env``
    """
    return SeededResets(env) if reseeds_every_reset(env) else env
