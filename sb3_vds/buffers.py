"""Serving the value ensemble from the model's own replay buffer (``HerReplayBuffer`` or ``DictReplayBuffer``).

The ensemble trains on the same transitions as the agent, without a second buffer: one large sample of
``K * B`` transitions is drawn and shuffled, and member k takes the k-th slice (reference facts: disjoint
minibatches plus separate initialisation are what make the members disagree where data is scarce).
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer


def _index_samples(samples: DictReplayBufferSamples, order: np.ndarray) -> DictReplayBufferSamples:
    index = th.as_tensor(order, device=samples.actions.device)
    return DictReplayBufferSamples(
        observations={key: value[index] for key, value in samples.observations.items()},
        actions=samples.actions[index],
        next_observations={key: value[index] for key, value in samples.next_observations.items()},
        dones=samples.dones[index],
        rewards=samples.rewards[index],
        discounts=None if samples.discounts is None else samples.discounts[index],
    )


def sample_ensemble_batch(
    replay_buffer: DictReplayBuffer,
    n_members: int,
    batch_size: int,
    rng: np.random.Generator,
    relabel: bool = False,
    env: VecNormalize | None = None,
) -> DictReplayBufferSamples:
    """Draw ``n_members * batch_size`` transitions in random order for :meth:`QEnsemble.train_step`.

    :param replay_buffer: the model's replay buffer
    :param n_members: K
    :param batch_size: transitions per member
    :param rng: generator for the indices and the shuffle (seeded from the model's seed)
    :param relabel: with a ``HerReplayBuffer``, include HER-relabelled transitions (the original trained the
        ensemble on real transitions only: ``ve_replay_strategy='none'``)
    :param env: the model's ``VecNormalize`` env, if any (as SB3 passes it to ``sample``)
    :return: the batch
    """
    total = n_members * batch_size
    if isinstance(replay_buffer, HerReplayBuffer):
        if relabel:
            samples = replay_buffer.sample(total, env=env)
        else:
            valid = np.flatnonzero(replay_buffer.ep_length > 0)
            if len(valid) == 0:
                raise RuntimeError("The replay buffer holds no finished episode yet: raise learning_starts.")
            batch_indices, env_indices = np.unravel_index(rng.choice(valid, size=total), replay_buffer.ep_length.shape)
            if not hasattr(replay_buffer, "_get_real_samples"):
                raise RuntimeError(
                    "This stable-baselines3 release has no HerReplayBuffer._get_real_samples (private API that sb3_vds uses "
                    "for real-only ensemble batches): install the versions of constraints.txt, or pass relabel=True."
                )
            return replay_buffer._get_real_samples(batch_indices, env_indices, env)
        # HerReplayBuffer.sample returns real samples first, then virtual ones: shuffle before splitting.
        return _index_samples(samples, rng.permutation(total))
    if isinstance(replay_buffer, DictReplayBuffer):
        upper = replay_buffer.buffer_size if replay_buffer.full else replay_buffer.pos
        if upper == 0:
            raise RuntimeError("The replay buffer is empty: the ensemble can only train after learning_starts.")
        if replay_buffer.full:
            # As ReplayBuffer.sample: skip the slot being overwritten (its next_obs is stale).
            batch_indices = (rng.integers(1, upper, size=total) + replay_buffer.pos) % replay_buffer.buffer_size
        else:
            batch_indices = rng.integers(0, upper, size=total)
        return replay_buffer._get_samples(batch_indices, env=env)
    raise TypeError(
        "VDS needs a dict-observation replay buffer (HerReplayBuffer or DictReplayBuffer), "
        f"got {type(replay_buffer).__name__}: use MultiInputPolicy with a goal-conditioned env."
    )
