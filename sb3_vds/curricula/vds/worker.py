"""The worker process that trains a :class:`~sb3_vds.curricula.vds.ensemble.QEnsemble` beside the policy's training.

:meth:`QEnsemble.train_in_background <sb3_vds.curricula.vds.ensemble.QEnsemble.train_in_background>` forks it once per
``learn()``: the ensemble's weights, targets and Adam state, and the frozen copy of the actor, are moved into
shared memory first (the same tensors, in place), so the worker's updates are the training process's, and
the actor's state copied into the frozen copy at each rollout's end is the worker's. Batches go through a
pipe as numpy arrays (pickled by value), replies (losses, seconds, or the worker's traceback) come back the
same way. A process, not a thread: both trainings are many small torch operations, and two threads of one
process contend for its interpreter lock (50k small operations took 0.60 s each on two threads against
0.14 s alone, on this project's 2-core machine).
"""

from __future__ import annotations

import multiprocessing
import sys
import time
import traceback
import weakref
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from sb3_vds.common.signals import ignore_stop_signals

if TYPE_CHECKING:
    from sb3_vds.curricula.vds.ensemble import QEnsemble


def can_fork() -> bool:
    """Whether the worker can be forked here (Linux: fork is safe with torch on CPU, as DataLoader's workers use
    it; macOS's system libraries are not, Windows has no fork)."""
    return sys.platform.startswith("linux")


class EnsembleWorker:
    """A forked process that trains ``ensemble`` (shared with this process) on the batches it is given.

    :param ensemble: the ensemble; its weights, targets and Adam state are moved into shared memory
    :param policy: the frozen copy of the policy that the targets bootstrap with; moved into shared memory
    """

    def __init__(self, ensemble: QEnsemble, policy: BasePolicy) -> None:
        if not can_fork():
            raise RuntimeError("The ensemble's worker process is forked: only on Linux; train in the loop elsewhere.")
        optimizer = ensemble.optimizer
        if not optimizer.state:
            # Adam creates its state at its first step: create it now, to share it. A step on zero gradients
            # changes no weight (its update is 0 / (0 + eps)); its step count is set back to 0, so the state is
            # exactly the one the first real step would create.
            for param in ensemble.q_net.parameters():
                param.grad = th.zeros_like(param)
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
            for state in optimizer.state.values():
                state["step"].zero_()
        # In place: the same tensors, now in shared memory, so the worker's updates are this process's.
        ensemble.q_net.share_memory()
        ensemble.q_target.share_memory()
        if ensemble.obs_normalizer is not None:
            # Its statistics are updated in place by this process before each cycle's batches are sent.
            ensemble.obs_normalizer.share_memory()
        for state in optimizer.state.values():
            for value in state.values():
                if isinstance(value, th.Tensor):
                    value.share_memory_()
        policy.share_memory()
        context = multiprocessing.get_context("fork")
        self._connection, child_end = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child_end, self._connection, ensemble, policy), name="sb3_vds-ensemble", daemon=True
        )
        self._process.start()
        child_end.close()
        # Ended by stop(), or at the latest when this object goes or the interpreter exits (before multiprocessing's
        # own exit handler, whose SIGTERM the worker ignores): also after an exception left learn() early.
        self._finalizer = weakref.finalize(self, _stop, self._connection, self._process)

    @property
    def pid(self) -> int | None:
        """The worker's process id."""
        return self._process.pid

    def submit(self, batches: DictReplayBufferSamples, n_steps: int) -> None:
        """Hand ``n_steps`` batches (concatenated, as :meth:`QEnsemble.train_steps` takes them) to the worker.

        :param batches: the batches
        :param n_steps: how many
        """
        self._connection.send((_as_arrays(batches), n_steps))

    def result(self) -> tuple[list[float], float]:
        """Wait for the oldest submitted updates: their losses and seconds; a RuntimeError naming the cause if
        the worker failed or died."""
        try:
            reply = self._connection.recv()
        except (EOFError, OSError):
            self._process.join(timeout=5)
            raise RuntimeError(
                f"The ensemble's worker process (pid {self.pid}) ended with exit code {self._process.exitcode} during "
                "its updates: out of memory, or killed. Train without it: VDSCallback(background_updates=False)."
            ) from None
        if reply[0] == "error":
            raise RuntimeError(f"The ensemble's worker process failed during its updates:\n{reply[1]}")
        return reply[1], reply[2]

    def stop(self) -> None:
        """End the worker (at once if it is idle; killed if it does not end within 10 s)."""
        self._finalizer()


def _stop(connection: Connection, process: Any) -> None:
    try:
        connection.send(None)
    except OSError:
        pass  # it is gone already
    connection.close()
    process.join(timeout=10)
    if process.is_alive():
        process.kill()  # SIGKILL: the worker ignores SIGTERM (see _serve)
        process.join()


def _as_arrays(samples: DictReplayBufferSamples) -> tuple[Any, ...]:
    """The fields of a batch as numpy arrays (dicts of them, None), to be pickled through the worker's pipe."""
    return tuple(
        None if field is None
        else {key: value.numpy() for key, value in field.items()} if isinstance(field, dict)
        else field.numpy()
        for field in samples
    )  # fmt: skip


def _as_samples(arrays: tuple[Any, ...]) -> DictReplayBufferSamples:
    """:func:`_as_arrays`'s inverse: the same values, the same dtypes."""
    fields = [
        None if field is None
        else {key: th.as_tensor(value) for key, value in field.items()} if isinstance(field, dict)
        else th.as_tensor(field)
        for field in arrays
    ]  # fmt: skip
    return DictReplayBufferSamples(*fields)  # type: ignore[arg-type]  # each field's type, in the tuple's order


def _serve(connection: Connection, parent_end: Connection, ensemble: QEnsemble, policy: BasePolicy) -> None:
    """The worker process: train the (shared) ensemble on each batch set it receives, until None or the end of
    the pipe (its parent gone)."""
    # The parent's end, copied by the fork: closed, so that the parent's death ends the pipe here.
    parent_end.close()
    # A Ctrl-C reaches every process of the terminal's group, a scheduler's SIGTERM or SIGUSR1 often too: the parent
    # decides (it stops this process when it stops), and the fork's copy of its handlers must not run here.
    ignore_stop_signals()
    # One thread, as DataLoader's forked workers: the parent's OpenMP threads are not in this process, and a
    # parallel region waiting for them never ends. (The parent's count when it uses one: the same numbers.)
    th.set_num_threads(1)
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if message is None:
            return
        arrays, n_steps = message
        start = time.perf_counter()
        try:
            losses, _ = ensemble.train_steps(_as_samples(arrays), n_steps, policy)
            reply: tuple[Any, ...] = ("done", losses, time.perf_counter() - start)
        except Exception:
            reply = ("error", traceback.format_exc())
        try:
            connection.send(reply)
        except OSError:  # the parent is gone (killed): nothing to report to
            return
