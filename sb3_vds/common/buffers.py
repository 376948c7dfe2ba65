"""Serving the value ensemble from the model's own replay buffer (``HerReplayBuffer`` or ``DictReplayBuffer``).

The ensemble trains on the same transitions as the agent, without a second buffer: one large sample of
``K * B`` transitions is drawn and shuffled, and member k takes the k-th slice (Section 3.2 of
the paper: disjoint minibatches plus separate initialisation make the members disagree where data is scarce).

:func:`grow_replay_buffer` lets a resumed run train past the budget its buffer was sized for.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch as th
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_vds.common.sb3_internals import current_episode_starts, dict_samples, real_samples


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
    ensemble_size: int,
    batch_size: int,
    rng: np.random.Generator,
    relabel: bool = False,
    env: VecNormalize | None = None,
) -> DictReplayBufferSamples:
    """Draw ``ensemble_size * batch_size`` transitions in random order for :meth:`QEnsemble.train_step`.

    :param replay_buffer: the model's replay buffer
    :param ensemble_size: K
    :param batch_size: transitions per member
    :param rng: generator for the indices and the shuffle (seeded from the model's seed); SB3's own draws
        (``HerReplayBuffer.sample``'s relabelling, ``DictReplayBuffer``'s env index) still come from numpy's
        global generator, which SB3 seeds from the model's seed
    :param relabel: with a ``HerReplayBuffer``, include HER-relabelled transitions (the original trained the
        ensemble on real transitions only: ``ve_replay_strategy='none'``)
    :param env: the model's ``VecNormalize`` env, if any (as SB3 passes it to ``sample``)
    :return: the batch
    """
    return draw_ensemble_batches(replay_buffer, 1, ensemble_size, batch_size, rng, relabel, env)()


def draw_ensemble_batches(
    replay_buffer: DictReplayBuffer,
    n_batches: int,
    ensemble_size: int,
    batch_size: int,
    rng: np.random.Generator,
    relabel: bool = False,
    env: VecNormalize | None = None,
) -> Callable[[], DictReplayBufferSamples]:
    """``n_batches`` draws of :func:`sample_ensemble_batch` in two parts: every random draw now, in order (the
    generators' streams as if sampled batch by batch); the gathering of all of them when the returned
    function is called, in one go: their rows one after the other, batch i at rows ``i*K*B .. (i+1)*K*B - 1``.

    The returned function only reads the buffer, so gathering later (before anything is added to it) gives the
    batches drawn now. Where SB3 draws while it gathers (relabelling, a
    ``DictReplayBuffer``'s env index), the batches are gathered here.

    :param n_batches: how many batches
    :return: a function that returns the batches, concatenated
    """
    if n_batches < 1:
        raise ValueError(f"n_batches={n_batches}: draw at least one batch.")
    total = ensemble_size * batch_size
    if isinstance(replay_buffer, HerReplayBuffer) and not relabel:
        # Only the filled slots can hold finished episodes (ep_length > 0): the same indices as the whole buffer's.
        filled = replay_buffer.ep_length if replay_buffer.full else replay_buffer.ep_length[: replay_buffer.pos]
        valid = np.flatnonzero(filled > 0)
        if len(valid) == 0:
            raise RuntimeError("The replay buffer holds no finished episode yet: raise learning_starts.")
        flat = np.concatenate([rng.choice(valid, size=total) for _ in range(n_batches)])
        batch_indices, env_indices = np.unravel_index(flat, replay_buffer.ep_length.shape)
        return real_samples(replay_buffer, batch_indices, env_indices, env)
    batches = []
    for _ in range(n_batches):
        if isinstance(replay_buffer, HerReplayBuffer):
            # HerReplayBuffer.sample returns real samples first, then virtual ones: shuffle before splitting.
            batches.append(_index_samples(replay_buffer.sample(total, env=env), rng.permutation(total)))
        elif isinstance(replay_buffer, DictReplayBuffer):
            upper = replay_buffer.buffer_size if replay_buffer.full else replay_buffer.pos
            if upper == 0:
                raise RuntimeError("The replay buffer is empty: the ensemble can only train after learning_starts.")
            if replay_buffer.full:
                # As ReplayBuffer.sample: skip the slot being overwritten (its next_obs is stale).
                batch_indices = (rng.integers(1, upper, size=total) + replay_buffer.pos) % replay_buffer.buffer_size
            else:
                batch_indices = rng.integers(0, upper, size=total)
            batches.append(dict_samples(replay_buffer, batch_indices, env))
        else:
            raise TypeError(
                "VDS needs a dict-observation replay buffer (HerReplayBuffer or DictReplayBuffer), "
                f"got {type(replay_buffer).__name__}: use MultiInputPolicy with a goal-conditioned env."
            )
    joined = concatenate_samples(batches)
    return lambda: joined


def concatenate_samples(batches: list[DictReplayBufferSamples]) -> DictReplayBufferSamples:
    """The rows of ``batches``, one batch after the other."""
    if len(batches) == 1:
        return batches[0]
    first = batches[0]
    return DictReplayBufferSamples(
        observations={key: th.cat([b.observations[key] for b in batches]) for key in first.observations},
        actions=th.cat([b.actions for b in batches]),
        next_observations={key: th.cat([b.next_observations[key] for b in batches]) for key in first.next_observations},
        dones=th.cat([b.dones for b in batches]),
        rewards=th.cat([b.rewards for b in batches]),
        discounts=None if first.discounts is None else th.cat([b.discounts for b in batches]),  # type: ignore[misc]
    )


#: Per-slot arrays of SB3's replay buffers (``(buffer_size, n_envs, ...)``, or a dict of them); HER's last three.
_SLOT_ARRAYS = (
    "observations",
    "next_observations",
    "actions",
    "rewards",
    "dones",
    "timeouts",
    "infos",
    "ep_start",
    "ep_length",
)


def _padded(array: np.ndarray, slots: int) -> np.ndarray:
    if array.dtype == object:
        # HerReplayBuffer.infos: one empty dict per new slot and env, as its constructor fills them.
        extra = np.empty((slots, *array.shape[1:]), dtype=object)
        for index in np.ndindex(extra.shape):
            extra[index] = {}
    else:
        extra = np.zeros((slots, *array.shape[1:]), dtype=array.dtype)
    return np.concatenate([array, extra])


def grow_replay_buffer(replay_buffer: ReplayBuffer, buffer_size: int, n_added: int | None = None) -> None:
    """Enlarge a replay buffer in place to ``buffer_size`` transitions (summed over envs, as SB3 counts them).

    For a run resumed with a larger budget than its buffer was sized for: a buffer that has never
    overwritten a transition holds them in order from slot 0, so appending empty slots gives the buffer a
    fresh run with ``buffer_size`` would hold at this point, and sampling (HER's included) depends only on
    the filled slots. A buffer sized to the budget is exactly full at the end (SB3 marks it ``full``): it
    can grow only if ``n_added`` shows that nothing was overwritten yet.

    :param replay_buffer: an SB3 ``ReplayBuffer``, ``DictReplayBuffer`` or ``HerReplayBuffer`` (or subclass)
    :param buffer_size: the new capacity, at least the current one
    :param n_added: transitions added since the buffer was created (an off-policy model's ``num_timesteps``)
    """
    n_envs = replay_buffer.n_envs
    slots = max(buffer_size // n_envs, 1)
    old = replay_buffer.buffer_size
    if slots < old:
        raise ValueError(
            f"Cannot shrink a replay buffer ({old * n_envs} transitions) to {buffer_size}: its transitions would be "
            "lost. Keep the buffer size, or start a new run."
        )
    if slots == old:
        return
    if replay_buffer.full and not (replay_buffer.pos == 0 and n_added == old * n_envs):
        raise ValueError(
            f"The replay buffer (size {old * n_envs}) has overwritten transitions ({n_added} added), so it cannot grow "
            f"to {buffer_size} as if it had been that large from the start: start a new run with "
            f"buffer_size={buffer_size} (--buffer-size {buffer_size} in python -m sb3_vds.train)."
        )
    unknown = [
        name
        for name, value in vars(replay_buffer).items()
        if name not in _SLOT_ARRAYS and isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[0] == old
    ]
    if unknown:
        raise TypeError(f"{type(replay_buffer).__name__} has per-slot arrays sb3_vds does not know how to grow: {unknown}.")
    for name in _SLOT_ARRAYS:
        value = getattr(replay_buffer, name, None)
        if isinstance(value, dict):
            setattr(replay_buffer, name, {key: _padded(array, slots - old) for key, array in value.items()})
        elif isinstance(value, np.ndarray):
            setattr(replay_buffer, name, _padded(value, slots - old))
    if replay_buffer.full:
        # Filled exactly once: the next transition goes to the first new slot, as in the larger buffer, and
        # so does the next episode of every env whose episode ended with the last slot (HER's bookkeeping).
        replay_buffer.full, replay_buffer.pos = False, old
        current_start = current_episode_starts(replay_buffer)
        if current_start is not None:
            current_start[current_start == 0] = old
    replay_buffer.buffer_size = slots


def replay_buffer_bytes(replay_buffer: ReplayBuffer) -> int:
    """The bytes of a replay buffer's arrays (about the size of its ``save_replay_buffer`` file).

    :param replay_buffer: SB3's buffer
    :return: the sum of its numpy arrays' ``nbytes``
    """
    total = 0
    for value in vars(replay_buffer).values():
        arrays = value.values() if isinstance(value, dict) else (value,)
        total += sum(array.nbytes for array in arrays if isinstance(array, np.ndarray))
    return total
