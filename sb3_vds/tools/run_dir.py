"""A training run's directory: the one place that names its files, the summary's schema, crash-safe writes.

A run directory (``python -m sb3_vds.train --log-dir DIR``) holds::

    evaluations.csv   one row per evaluation (EVAL_FIELDS)
    progress.csv      SB3's training log (sb3_vds.tools.logger)
    summary.json      the finished run's summary (SUMMARY_FIELDS)
    run.json          the run's configuration, written when it starts (before any result)
    final_model.zip   the final model, with the curriculum's state
    heatmaps/         the mazes' frontier heatmaps (--heatmap-freq)
    checkpoint/       model.zip, replay_buffer.pkl, chosen_goals.npy, random_state.json, meta.json
    events.out.tfevents.*  TensorBoard's log (--tensorboard), one file per start or resume
    run.lock          held (an OS file lock) by the process that trains the run, with its pid

Every file but TensorBoard's (appended to; its reader skips a record cut short) is written to a temporary file,
fsynced and renamed over the old one, so a process killed at any instant leaves the old or the new version; a
temporary file is always created anew, so that a link planted under its name is never followed. A checkpoint
is written into ``checkpoint.tmp/`` and swapped in by two renames; it counts as complete only when its
``meta.json`` parses and every file that meta.json lists is there with the size it records, and a resume
also checks each file's SHA-256 digest. ``--overwrite`` removes only the files named here.
"""

from __future__ import annotations

import csv
import errno
import hashlib
import io
import json
import os
import re
import shutil
import warnings
from collections.abc import Callable, Iterable, Mapping
from typing import IO, Any

from sb3_vds.common.atomic_files import atomic_write, fsync_dir, fsync_file

EVALUATIONS_FILE = "evaluations.csv"
PROGRESS_FILE = "progress.csv"
SUMMARY_FILE = "summary.json"
FINAL_MODEL_FILE = "final_model.zip"
#: SB3's ``save`` adds ``.zip`` to other names, so the final model's temporary file ends in ``.zip`` too.
FINAL_MODEL_TMP_FILE = "final_model.tmp.zip"
HEATMAPS_DIR = "heatmaps"
CHECKPOINT_DIR = "checkpoint"
RUN_FILE = "run.json"

#: The checkpoint's files: the model (with the curriculum's state), the replay buffer, every goal the
#: curriculum chose so far (MazeC's unreachable goal share), the random streams and, written last, the metadata.
MODEL_FILE = "model.zip"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
CHOSEN_GOALS_FILE = "chosen_goals.npy"
RANDOM_STATE_FILE = "random_state.json"
#: The random streams as sb3_vds < 0.6 wrote them (a pickle: read only through an allow-list of data types).
LEGACY_RANDOM_STATE_FILE = "random_state.pkl"
META_FILE = "meta.json"
#: Every name a checkpoint directory may hold (the temporary files of its atomic writes included).
CHECKPOINT_FILES = (MODEL_FILE, REPLAY_BUFFER_FILE, CHOSEN_GOALS_FILE, RANDOM_STATE_FILE, LEGACY_RANDOM_STATE_FILE, META_FILE)
#: The lock file: held by the process that trains the run (see :class:`RunLock`).
LOCK_FILE = "run.lock"

#: How TensorBoard's event files are named (``events.out.tfevents.<time>.<host>.<pid>.<n>``); ``--overwrite``
#: removes those too (else TensorBoard shows both runs), and only those.
TENSORBOARD_FILE = re.compile(r"events\.out\.tfevents\.\d+\..+\.\d+\.\d+")
#: How the heatmaps' files are named (``step_<N>.npz`` and ``.png``).
HEATMAP_FILE = re.compile(r"step_\d+\.(npz|png)(\.tmp)?")
#: The files a run writes at the top of its directory (``--overwrite`` removes them, their temporary files too).
RUN_FILES = (EVALUATIONS_FILE, PROGRESS_FILE, SUMMARY_FILE, FINAL_MODEL_FILE, RUN_FILE)
#: What a run writes into its directory.
RUN_OUTPUTS = (*RUN_FILES, HEATMAPS_DIR, CHECKPOINT_DIR)
#: Write errors that a full disk, a quota or a read-only directory raise: reported in one line, not a traceback.
WRITE_ERRNOS = frozenset(
    code for code in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EROFS, errno.EACCES, errno.EFBIG) if code
)

#: Columns of ``evaluations.csv``.
EVAL_FIELDS = ("timesteps", "success_rate", "success_rate_all", "mean_return", "wall_seconds")

#: ``summary.json``'s keys and types: the ones every run writes, then the optional ones (``unreachable_goal_share``
#: on the mazes; ``command``, ``note`` and ``earlier_commands`` added by the benchmark runner).
SUMMARY_FIELDS: dict[str, type | tuple[type, ...]] = {
    "method": str,
    "env": str,
    "seed": int,
    "timesteps": int,
    "wall_seconds": (int, float),
    "eval_seconds": (int, float),
    "curriculum_update_seconds": (int, float),
    "curriculum_candidates_seconds": (int, float),
    "curriculum_scoring_seconds": (int, float),
    "curriculum_set_goal_seconds": (int, float),
}
#: Counters that sb3_vds < 0.5.3 wrote under another name, in summaries and checkpoints: the seconds of the
#: curriculum's own training (VDS's ensemble updates, MEGA's and OMEGA's density fits) were "vds_update_seconds".
RENAMED_COUNTERS = {"vds_update_seconds": "curriculum_update_seconds"}
#: Summary keys that sb3_vds < 0.6 wrote under another name (read under the new one).
RENAMED_SUMMARY_KEYS = {**RENAMED_COUNTERS, "infeasible_goal_share": "unreachable_goal_share"}
OPTIONAL_SUMMARY_FIELDS: dict[str, type | tuple[type, ...]] = {
    "counters_since_timesteps": int,
    "sb3_vds_version": str,
    "cpu": str,
    "unreachable_goal_share": (int, float),
    "command": str,
    "note": str,
    "earlier_commands": list,
    "segments": list,
}


def make_fresh_dir(path: str) -> None:
    """Create the empty directory ``path``, removing what was there (a link is removed, never followed)."""
    if os.path.islink(path) or os.path.isfile(path):
        os.unlink(path)
    elif os.path.isdir(path):
        shutil.rmtree(path)
    os.mkdir(path)


def file_digest(path: str) -> str:
    """The SHA-256 digest of a file, in hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_error_message(error: OSError, needed: int | None = None, where: str | None = None) -> str:
    """One line for a write that a full disk, a quota or a read-only directory refused: the path, the bytes
    needed where known, the space left, and what to do.

    :param error: the error
    :param needed: about how many bytes the write needs
    :param where: the file or directory being written, when the error does not name it
    """
    path = error.filename or where or "the run directory"
    reason = error.strerror or type(error).__name__
    text = f"cannot write {path}: {reason}"
    directory = os.path.dirname(os.path.abspath(path))
    while directory and not os.path.isdir(directory):
        directory = os.path.dirname(directory)
    try:
        usage = shutil.disk_usage(directory)
        free = f"{usage.free / 1e6:.1f} MB free on that disk"
    except OSError:
        free = ""
    if needed is not None:
        text += f" (it needs about {needed / 1e6:.1f} MB{', ' + free if free else ''})"
    elif free:
        text += f" ({free})"
    if error.errno in (errno.EROFS, errno.EACCES):
        return f"{text}: make the directory writable or pass another --log-dir; nothing partial was left behind."
    return f"{text}: free space (or pass another --log-dir), then --resume; nothing partial was left behind."


_WARNED_UNLOCKED = False


def _warn_unlocked(directory: str) -> None:
    global _WARNED_UNLOCKED
    if not _WARNED_UNLOCKED:
        _WARNED_UNLOCKED = True
        warnings.warn(
            f"sb3_vds cannot lock {directory} on this platform (no fcntl): nothing keeps a second process from "
            "training into the same run directory. Start one process per --log-dir (warned once).",
            RuntimeWarning,
            stacklevel=4,
        )


class RunLock:
    """An OS file lock on a run directory (``run.lock``), held for a run's life: one process trains a run at a time.

    ``flock`` on Linux and macOS: the lock goes with the process, so a killed run never leaves it held. The file
    keeps the holder's pid for the message of a second process. Elsewhere (Windows) no lock is taken, and
    taking it warns once that nothing keeps a second process off the run directory.

    :param path: the run directory
    :param name: the lock file's name in it (the benchmark runner holds its own beside the training process's)
    """

    def __init__(self, path: str, name: str = LOCK_FILE) -> None:
        self.path = os.path.join(path, name)
        self._fd: int | None = None

    def acquire(self) -> None:
        """Take the lock, or raise a ValueError naming the process that holds it."""
        holder = self._take()
        if holder is not None:
            pid = f"process {holder}" if holder.isdigit() else holder
            raise ValueError(
                f"{os.path.dirname(self.path)} is in use by {pid} (it holds {os.path.basename(self.path)}): wait "
                f"for it to finish or stop it{f' (kill -TERM {holder})' if holder.isdigit() else ''}, or pass "
                "another --log-dir."
            )

    def try_acquire(self) -> bool:
        """Take the lock if no live process holds it; False if one does."""
        return self._take() is None

    def _take(self) -> str | None:
        """Take the lock and return None, or return what the file says of the process that holds it."""
        try:
            import fcntl
        except ImportError:  # Windows
            _warn_unlocked(os.path.dirname(self.path))
            return None
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(self.path, flags, 0o644)
        except OSError as error:
            if error.errno == errno.ELOOP:
                raise ValueError(f"{self.path} is a link: remove it (sb3_vds's lock file is a plain file).") from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            return holder
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return None

    def release(self) -> None:
        """Release the lock (the file stays; the next run takes it again)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def atomic_write_json(path: str, data: Any) -> None:
    """:func:`atomic_write` of ``data`` as indented JSON."""
    atomic_write(path, lambda file: json.dump(data, file, indent=1))


def read_json(path: str, what: str) -> Any:
    """``path``'s JSON, or a ValueError naming the file when it is not valid JSON.

    :param path: the file
    :param what: what the file is, for the message (e.g. "the checkpoint's metadata")
    :return: the parsed content
    """
    try:
        with open(path) as file:
            return json.load(file)
    except json.JSONDecodeError as error:
        raise ValueError(
            f"{path} ({what}) is not valid JSON ({error.msg} at line {error.lineno}): the file is damaged."
        ) from None


#: A checkpoint's ``meta.json``: the keys a resume reads and their types (``counters`` is absent before 0.5.3,
#: ``segments``, the processes that trained it, before 0.6).
META_FIELDS: dict[str, type | tuple[type, ...]] = {"timesteps": int, "wall_seconds": (int, float), "config": dict}


def check_checkpoint_meta(meta: Any, path: str) -> dict[str, Any]:
    """Refuse a checkpoint's metadata whose keys lack or have the wrong types, naming the file and the key.

    :param meta: the parsed ``meta.json``
    :param path: its file, for the message
    :return: the metadata
    """
    fix = "the file was edited or damaged; restore it, or pass --overwrite to start the run again"
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: a checkpoint's metadata is a JSON object, got {type(meta).__name__}: {fix}.")
    for key, kind in META_FIELDS.items():
        if not isinstance(meta.get(key), kind) or isinstance(meta.get(key), bool):
            raise ValueError(f"{path}: its {key!r} is {meta.get(key)!r}, not a {_type_name(kind)}: {fix}.")
    counters = meta.get("counters")
    if counters is not None and (
        not isinstance(counters, dict)
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in counters.values())
    ):
        raise ValueError(f"{path}: its 'counters' are {counters!r}, not numbers by name: {fix}.")
    segments = meta.get("segments")
    if segments is not None and (
        not isinstance(segments, list)
        or not all(isinstance(s, dict) and isinstance(s.get("from_timesteps"), int) for s in segments)
    ):
        raise ValueError(f"{path}: its 'segments' are {segments!r}, not a list of {{'from_timesteps': int, ...}}: {fix}.")
    return meta


def check_summary(summary: Any, path: str) -> dict[str, Any]:
    """Validate a summary against :data:`SUMMARY_FIELDS`; raise a ValueError naming the file and the key.

    :param summary: the parsed ``summary.json``
    :param path: its file, for the message
    :return: the summary
    """
    if not isinstance(summary, dict):
        raise ValueError(f"{path}: a run summary is a JSON object, got {type(summary).__name__}.")
    summary = rename_counters(summary, RENAMED_SUMMARY_KEYS, f"{path}'s keys")
    missing = [key for key in SUMMARY_FIELDS if key not in summary]
    if missing:
        raise ValueError(f"{path}: the run summary lacks {missing}: it was not written by sb3_vds, or is damaged.")
    for key, kind in {**SUMMARY_FIELDS, **OPTIONAL_SUMMARY_FIELDS}.items():
        if key in summary and (not isinstance(summary[key], kind) or isinstance(summary[key], bool)):
            raise ValueError(f"{path}: the summary's {key!r} is {summary[key]!r}, not a {_type_name(kind)}.")
    return summary


def rename_counters(
    counters: dict[str, Any], renames: Mapping[str, str] = RENAMED_COUNTERS, source: str = "Run counters"
) -> dict[str, Any]:
    """``counters`` (a summary, or a checkpoint's counters) with the old names in ``renames`` updated.

    :param counters: as read from the file
    :param renames: old name to new name (:data:`RENAMED_COUNTERS`; the benchmarks' cost.csv passes its columns')
    :param source: what holds ``counters``, for the message
    :return: a copy under the current names (a file holding both the old and the new name is refused)
    """
    renamed = dict(counters)
    for old, new in renames.items():
        if old in renamed:
            if new in renamed:
                raise ValueError(f"{source} hold both {old!r} and {new!r} (one is the other's old name): damaged.")
            renamed[new] = renamed.pop(old)
    return renamed


def _type_name(kind: type | tuple[type, ...]) -> str:
    return " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))


def parse_evaluations(text: str, path: str) -> list[dict[str, float]]:
    """The rows of an ``evaluations.csv``, as numbers; a ValueError names the file and line of a bad row.

    :param text: the file's content
    :param path: the file, for the message
    :return: the rows, ``timesteps`` as int, the other fields as float
    """
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        return []
    missing = [field for field in ("timesteps", "success_rate") if field not in reader.fieldnames]
    if missing:
        raise ValueError(f"{path}: the header lacks {missing}: not an sb3_vds evaluations file.")
    rows = []
    for line, row in enumerate(reader, start=2):
        try:
            parsed: dict[str, float] = {"timesteps": int(row["timesteps"])}
            parsed.update({key: float(value) for key, value in row.items() if key != "timesteps" and key is not None})
        except (TypeError, ValueError):
            raise ValueError(
                f"{path}, line {line}: {','.join(str(value) for value in row.values())!r} is not a row of numbers: "
                "fix or delete that line."
            ) from None
        rows.append(parsed)
    return rows


class RunDirectory:
    """The files of one run's directory (see the module's docstring).

    :param path: the run directory
    """

    def __init__(self, path: str) -> None:
        self.path = path

    def file(self, name: str) -> str:
        """The path of the run's file ``name`` (one of this module's ``*_FILE``/``*_DIR`` names)."""
        return os.path.join(self.path, name)

    @property
    def checkpoint(self) -> str:
        """The checkpoint directory."""
        return self.file(CHECKPOINT_DIR)

    def checkpoint_file(self, name: str) -> str:
        """The path of file ``name`` of the checkpoint (``MODEL_FILE``, ``REPLAY_BUFFER_FILE``, ...)."""
        return os.path.join(self.checkpoint, name)

    def prepare(self) -> None:
        """Create the directory, with a clear error when the path names a file."""
        if os.path.exists(self.path) and not os.path.isdir(self.path):
            raise ValueError(f"--log-dir {self.path} is a file, not a directory: pass a directory for the run.")
        os.makedirs(self.path, exist_ok=True)

    def lock(self) -> RunLock:
        """The directory's lock, to hold in a ``with`` block for the run's life (see :class:`RunLock`)."""
        return RunLock(self.path)

    def holds_results(self) -> bool:
        """Whether the directory holds anything a run writes."""
        return any(os.path.exists(self.file(name)) for name in RUN_OUTPUTS) or self.complete_checkpoint() is not None

    def clear(self) -> None:
        """Remove the files a run writes (``--overwrite``), and only those: a checkpoint directory that holds
        other files is refused before anything is removed (its swap would delete them later); other files in
        ``heatmaps/`` and the directory itself stay."""
        os.makedirs(self.path, exist_ok=True)
        checkpoints = [self.file(f"{CHECKPOINT_DIR}{suffix}") for suffix in ("", ".tmp", ".old")]
        foreign = []
        for directory in checkpoints:
            if os.path.isdir(directory) and not os.path.islink(directory):
                own = {*CHECKPOINT_FILES, *(f"{name}.tmp" for name in CHECKPOINT_FILES)}
                foreign += [os.path.join(directory, name) for name in sorted(os.listdir(directory)) if name not in own]
        if foreign:
            raise ValueError(
                f"{', '.join(foreign)}: not written by sb3_vds, in the run's checkpoint directory, which --overwrite "
                "replaces: move it out of the run directory first."
            )
        names = [*RUN_FILES, FINAL_MODEL_TMP_FILE, *(f"{name}.tmp" for name in (*RUN_FILES, FINAL_MODEL_TMP_FILE))]
        names += [name for name in os.listdir(self.path) if TENSORBOARD_FILE.fullmatch(name)]
        for name in names:
            if os.path.lexists(self.file(name)):
                os.unlink(self.file(name))
        for directory in checkpoints:
            if os.path.islink(directory):
                os.unlink(directory)
            elif os.path.isdir(directory):
                shutil.rmtree(directory)
        heatmaps = self.file(HEATMAPS_DIR)
        if os.path.isdir(heatmaps) and not os.path.islink(heatmaps):
            for name in os.listdir(heatmaps):
                if HEATMAP_FILE.fullmatch(name):
                    os.unlink(os.path.join(heatmaps, name))
            if not os.listdir(heatmaps):
                os.rmdir(heatmaps)

    def write_run_config(self, config: dict[str, Any]) -> None:
        """Record a new run's configuration before it writes any result (``run.json``)."""
        atomic_write_json(self.file(RUN_FILE), config)

    def unfinished_start(self) -> dict[str, Any] | None:
        """The configuration of a run that stopped before its first checkpoint was complete, else None.

        Such a run left ``run.json`` and maybe evaluation rows, but no checkpoint (not even a damaged
        ``checkpoint/``: an interrupted first checkpoint is only ``checkpoint.tmp/``) and no summary. Its
        rows come from the seed alone, so training it again from step 0 gives them again.
        """
        if not os.path.exists(self.file(RUN_FILE)) or os.path.exists(self.file(SUMMARY_FILE)):
            return None
        if any(os.path.isdir(self.file(name)) for name in (CHECKPOINT_DIR, f"{CHECKPOINT_DIR}.old")):
            return None
        config = read_json(self.file(RUN_FILE), "the run's configuration")
        if not isinstance(config, dict):
            raise ValueError(f"{self.file(RUN_FILE)} is not a run configuration: pass --overwrite to start the run again.")
        return config

    # Checkpoints -------------------------------------------------------------------------------------

    def write_checkpoint(
        self, write_files: Callable[[str], Iterable[str]], meta: dict[str, Any], size_hint: int | None = None
    ) -> None:
        """Write a checkpoint and swap it in for the previous one.

        A write that a full disk or a read-only directory refuses removes ``checkpoint.tmp/`` (the previous
        checkpoint stays) and raises a :class:`CheckpointWriteError` with one line naming the path and the bytes needed.

        :param write_files: writes the checkpoint's files into the directory it is given and returns their names
        :param meta: the checkpoint's metadata (``timesteps``, ``wall_seconds``, ``counters``, ``config``)
        :param size_hint: about how many bytes the checkpoint takes (for the message of a full disk)
        """
        target = self.checkpoint
        tmp, old = f"{target}.tmp", f"{target}.old"
        try:
            make_fresh_dir(tmp)
            names = list(write_files(tmp))
            for name in names:
                fsync_file(os.path.join(tmp, name))
            files = {
                name: {"bytes": os.path.getsize(os.path.join(tmp, name)), "sha256": file_digest(os.path.join(tmp, name))}
                for name in names
            }
            # meta.json comes last and lists every file: its presence and the sizes make the checkpoint complete.
            atomic_write_json(os.path.join(tmp, META_FILE), {**meta, "files": files})
        except OSError as error:
            shutil.rmtree(tmp, ignore_errors=True)
            if error.errno in WRITE_ERRNOS:
                previous = self.checkpoint_bytes(target)
                needed = max(previous or 0, size_hint or 0) or None
                raise CheckpointWriteError(write_error_message(error, needed, where=tmp)) from error
            raise
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        if os.path.islink(old):
            os.unlink(old)
        shutil.rmtree(old, ignore_errors=True)
        if os.path.exists(target):
            os.rename(target, old)
        os.rename(tmp, target)
        fsync_dir(self.path)
        shutil.rmtree(old, ignore_errors=True)

    @staticmethod
    def checkpoint_bytes(directory: str) -> int | None:
        """The bytes of a complete checkpoint's files as its ``meta.json`` records them (None: none there)."""
        try:
            with open(os.path.join(directory, META_FILE)) as file:
                files = json.load(file)["files"]
            return sum(entry["bytes"] if isinstance(entry, dict) else int(entry) for entry in files.values())
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None

    @staticmethod
    def checkpoint_problem(directory: str, digests: bool = False) -> str | None:
        """Why ``directory`` is not a complete checkpoint, or None when it is.

        :param directory: a checkpoint directory
        :param digests: also check each file's SHA-256 against the one recorded (a resume does; checkpoints of
            sb3_vds < 0.6 record sizes only)
        """
        if os.path.islink(directory):
            return "it is a link"
        meta_path = os.path.join(directory, META_FILE)
        if not os.path.exists(meta_path):
            return f"it has no {META_FILE}"
        try:
            with open(meta_path) as file:
                meta = json.load(file)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return f"its {META_FILE} is not valid JSON"
        files = meta.get("files") if isinstance(meta, dict) else None
        if not isinstance(files, dict):
            return f"its {META_FILE} lists no files (written by sb3_vds < 0.5)"
        for name, entry in files.items():
            size, digest = (entry.get("bytes"), entry.get("sha256")) if isinstance(entry, dict) else (entry, None)
            path = os.path.join(directory, name)
            if not isinstance(name, str) or os.path.basename(name) != name or name not in CHECKPOINT_FILES:
                return f"its {META_FILE} lists {name!r}, not a checkpoint file"
            if not isinstance(size, int) or isinstance(size, bool):
                return f"its {META_FILE} records {size!r} bytes for {name}"
            if os.path.islink(path) or not os.path.isfile(path):
                return f"{name} is missing" if not os.path.lexists(path) else f"{name} is not a plain file"
            if os.path.getsize(path) != size:
                return f"{name} has {os.path.getsize(path)} bytes, not the {size} it was written with"
            if digests and digest is not None and file_digest(path) != digest:
                return f"{name} does not match the SHA-256 digest its {META_FILE} records (it changed after the write)"
        return None

    def complete_checkpoint(self) -> str | None:
        """The newest complete checkpoint directory: ``checkpoint/``, or, when a process was killed between the
        swap's two renames, the ``.tmp`` it had finished or else the ``.old`` it had moved aside."""
        target = self.checkpoint
        for candidate in (target, f"{target}.tmp", f"{target}.old"):
            if os.path.isdir(candidate) and self.checkpoint_problem(candidate) is None:
                return candidate
        return None

    def damaged_checkpoint(self) -> str | None:
        """A message for a checkpoint directory that exists but is not complete (and none other is), else None."""
        if self.complete_checkpoint() is not None:
            return None
        target = self.checkpoint
        for candidate in (target, f"{target}.old"):
            problem = self.checkpoint_problem(candidate) if os.path.isdir(candidate) else None
            if problem is not None:
                return f"{candidate} is not a complete checkpoint: {problem}"
        return None

    def recover_checkpoint(self) -> None:
        """Finish the swap a killed process left half-done, so that ``checkpoint/`` is the newest complete one
        (only from the process that owns the run); an incomplete ``.tmp`` is removed."""
        target = self.checkpoint
        found = self.complete_checkpoint()
        if found is not None and found != target:
            shutil.rmtree(target, ignore_errors=True)
            os.rename(found, target)
        for leftover in (f"{target}.tmp", f"{target}.old"):
            shutil.rmtree(leftover, ignore_errors=True)

    def read_checkpoint_meta(self) -> dict[str, Any] | None:
        """The metadata of the newest complete checkpoint (half-done swaps included), or None if there is none."""
        found = self.complete_checkpoint()
        if found is None:
            return None
        meta = read_json(os.path.join(found, META_FILE), "the checkpoint's metadata")
        return meta if isinstance(meta, dict) else None

    # Evaluations -------------------------------------------------------------------------------------

    def read_evaluations(self) -> list[dict[str, float]]:
        """The rows of ``evaluations.csv`` (none if it does not exist)."""
        path = self.file(EVALUATIONS_FILE)
        if not os.path.exists(path):
            return []
        with open(path, newline="") as file:
            return parse_evaluations(file.read(), path)

    def _write_evaluations(self, rows: list[dict[str, Any]]) -> None:
        def write(file: IO[Any]) -> None:
            writer = csv.DictWriter(file, fieldnames=EVAL_FIELDS, extrasaction="ignore")
            writer.writeheader()
            writer.writerows({key: _csv_value(key, row[key]) for key in EVAL_FIELDS if key in row} for row in rows)

        atomic_write(self.file(EVALUATIONS_FILE), write)

    def append_evaluation(self, row: dict[str, Any]) -> None:
        """Add one row to ``evaluations.csv`` (the whole file is rewritten atomically: never a half row)."""
        self._write_evaluations([*self.read_evaluations(), row])

    def trim_evaluations(self, timesteps: int) -> None:
        """Drop the rows newer than the checkpoint a run resumes from (they will be redone)."""
        rows = self.read_evaluations()
        kept = [row for row in rows if row["timesteps"] <= timesteps]
        if len(kept) != len(rows):
            self._write_evaluations(kept)

    # Summary -----------------------------------------------------------------------------------------

    def write_summary(self, summary: dict[str, Any]) -> None:
        """Write ``summary.json`` (checked against :data:`SUMMARY_FIELDS` first)."""
        path = self.file(SUMMARY_FILE)
        atomic_write_json(path, check_summary(summary, path))

    def read_summary(self) -> dict[str, Any]:
        """The run's ``summary.json``, checked against :data:`SUMMARY_FIELDS`."""
        path = self.file(SUMMARY_FILE)
        return check_summary(read_json(path, "a run summary"), path)


class CheckpointWriteError(OSError):
    """A checkpoint that a full disk, a quota or a read-only directory refused; its message is one line."""


def _csv_value(key: str, value: Any) -> Any:
    # Integers stay integers in the file (timesteps), as the rows were always written.
    return int(value) if key == "timesteps" else value
