"""Crash-safe file writes: a temporary file, fsynced and renamed over the old one, so that a process killed at any
instant leaves the old version or the new one, never half of either."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import IO, Any


def fsync_dir(path: str) -> None:
    """Make a rename inside directory ``path`` durable.

    :param path: the directory ("" for the current one)
    """
    fd = os.open(path or ".", os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: str) -> None:
    """Flush a file written by other code (SB3's ``save``) to disk.

    :param path: the file
    """
    with open(path, "rb") as file:
        os.fsync(file.fileno())


def open_new(path: str, binary: bool = False) -> IO[Any]:
    """Open a new file at ``path`` for writing; whatever was there (a stale file, a planted link) is removed first,
    and the file is created exclusively, never through a link.

    :param path: the file to create
    :param binary: open it in binary mode
    :return: the open file
    """
    if os.path.lexists(path):
        os.unlink(path)  # removes a link itself, never its target
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags, 0o644)
    return os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")


def remove_quietly(path: str) -> None:
    """Remove ``path`` (a link itself, never its target) if it is there; an error is ignored.

    :param path: the file
    """
    try:
        if os.path.lexists(path):
            os.unlink(path)
    except OSError:
        pass


def atomic_write(path: str, write: Callable[[IO[Any]], object], binary: bool = False) -> None:
    """Write ``path`` through ``write(file)`` into a temporary file, fsync it and rename it over ``path``.

    :param path: the file to (re)write
    :param write: writes the whole content to the open file it is given
    :param binary: open the temporary file in binary mode
    """
    tmp = f"{path}.tmp"
    try:
        with open_new(tmp, binary) as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException as error:
        remove_quietly(tmp)  # a full disk, or a second Ctrl-C: the old version stays, nothing half-written
        if isinstance(error, OSError) and error.filename is None:  # raised by a write inside ``write``
            raise OSError(error.errno, error.strerror, tmp) from error
        raise
    fsync_dir(os.path.dirname(path))
