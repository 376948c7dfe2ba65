"""Errors raised inside a ``SubprocVecEnv`` worker, carried to the main process with their real message.

SB3's worker lets an exception kill its process: the traceback goes to the worker's stderr and the main
process only sees ``EOFError``/``ConnectionResetError``. :class:`~sb3_vds.CurriculumGoalWrapper` catches the
errors of the curriculum's calls (``sample_goals``, ``set_goal``) and returns a :class:`WorkerError`, and those
of the env's own ``step``/``reset`` in the info dict under :data:`INFO_KEY`; the curriculum re-raises them in
the main process.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")

#: The info key under which a worker's ``step``/``reset`` returns its error instead of dying.
INFO_KEY = "sb3_vds_worker_error"

#: Exceptions re-raised with their own type (others become RuntimeError with the type's name).
_REBUILT = {error.__name__: error for error in (ValueError, TypeError, KeyError, IndexError, AttributeError, RuntimeError)}


@dataclass
class WorkerError:
    """An exception of a worker process, as picklable text.

    :param type_name: the exception's class name
    :param message: ``str(exception)``
    :param worker_traceback: the formatted traceback inside the worker
    """

    type_name: str
    message: str
    worker_traceback: str

    def to_exception(self, call: str) -> Exception:
        """The exception to raise in the main process.

        :param call: what the curriculum called, for the message (e.g. ``"sample_goals of env 1"``)
        :return: an exception of the same type where possible, whose message is the worker's
        """
        error_class = _REBUILT.get(self.type_name, RuntimeError)
        prefix = "" if self.type_name in _REBUILT else f"{self.type_name}: "
        return error_class(
            f"{prefix}{self.message}\n(raised in the SubprocVecEnv worker by {call}; worker traceback:\n"
            f"{self.worker_traceback})"
        )


def run_captured(function: Callable[..., T], *args: Any) -> T | WorkerError:
    """Call ``function(*args)``; return a :class:`WorkerError` instead of raising.

    :param function: the call to make
    :param args: its arguments
    :return: its result, or the error it raised
    """
    try:
        return function(*args)
    except Exception as error:  # every error must reach the main process
        return WorkerError(type(error).__name__, str(error), traceback.format_exc())


def raise_worker_error(result: Any, call: str) -> Any:
    """Raise ``result`` in this process if it is a :class:`WorkerError`, else return it.

    :param result: what a worker returned
    :param call: what was called, for the message
    :return: ``result``
    """
    if isinstance(result, WorkerError):
        raise result.to_exception(call)
    return result


def raise_info_errors(infos: Any, call: str) -> None:
    """Raise the first :class:`WorkerError` that a worker's ``step``/``reset`` put into its info dict.

    :param infos: the vec env's infos (one dict per env)
    :param call: what was called, for the message (``"step()"``, ``"reset()"``)
    """
    for index, info in enumerate(infos or ()):
        error = info.get(INFO_KEY) if isinstance(info, dict) else None
        if isinstance(error, WorkerError):
            raise error.to_exception(f"the env's own {call} of env {index}")
