"""A training run's directory: the one place that names its files, the summary's schema, crash-safe writes.

A run directory (``python -m sb3_vds.train --log-dir DIR``) holds::

    evaluations.csv   one row per evaluation (EVAL_FIELDS)
    progress.csv      SB3's training log (sb3_vds.tools.logger)
    summary.json      the finished run's summary (SUMMARY_FIELDS)
    run.json          the run's configuration, written when it starts (before any result)
    final_model.zip   the final model, with the curriculum's state
    heatmaps/         the mazes' frontier heatmaps (--heatmap-freq)
    checkpoint/       model.zip, replay_buffer.pkl, chosen_goals.npy, random_state.pkl, meta.json
    events.out.tfevents.*  TensorBoard's log (--tensorboard), one file per start or resume

Every file but TensorBoard's (appended to; its reader skips a record cut short) is written to a temporary file,
fsynced and renamed over the old one, so a process killed at any instant leaves the old or the new version. A
checkpoint is written into ``checkpoint.tmp/`` and swapped in by two renames; it counts as complete only when
its ``meta.json`` parses and every file that meta.json lists is there with the size it records.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from collections.abc import Callable, Iterable, Mapping
from typing import IO, Any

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
#: curriculum chose so far (MazeC's infeasible share), the random streams and, written last, the metadata.
MODEL_FILE = "model.zip"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
CHOSEN_GOALS_FILE = "chosen_goals.npy"
RANDOM_STATE_FILE = "random_state.pkl"
META_FILE = "meta.json"

#: How TensorBoard's event files are named; ``--overwrite`` removes them too (else TensorBoard shows both runs).
TENSORBOARD_PREFIX = "events.out.tfevents."
#: What a run writes into its directory (``--overwrite`` removes them first).
RUN_OUTPUTS = (EVALUATIONS_FILE, PROGRESS_FILE, SUMMARY_FILE, FINAL_MODEL_FILE, HEATMAPS_DIR, CHECKPOINT_DIR, RUN_FILE)

#: Columns of ``evaluations.csv``.
EVAL_FIELDS = ("timesteps", "success_rate", "success_rate_all", "mean_return", "wall_seconds")

#: ``summary.json``'s keys and types: the ones every run writes, then the optional ones (``infeasible_goal_share``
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
OPTIONAL_SUMMARY_FIELDS: dict[str, type | tuple[type, ...]] = {
    "counters_since_timesteps": int,
    "sb3_vds_version": str,
    "infeasible_goal_share": (int, float),
    "command": str,
    "note": str,
    "earlier_commands": list,
}


def fsync_dir(path: str) -> None:
    """Make a rename inside directory ``path`` durable."""
    fd = os.open(path or ".", os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str, write: Callable[[IO[Any]], None], binary: bool = False) -> None:
    """Write ``path`` through ``write(file)`` into a temporary file, fsync it and rename it over ``path``.

    :param path: the file to (re)write
    :param write: writes the whole content to the open file it is given
    :param binary: open the temporary file in binary mode
    """
    tmp = f"{path}.tmp"
    with open(tmp, "wb" if binary else "w", newline=None if binary else "") as file:
        write(file)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)
    fsync_dir(os.path.dirname(path))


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


def fsync_file(path: str) -> None:
    """Flush a file written by other code (SB3's ``save``) to disk."""
    with open(path, "rb") as file:
        os.fsync(file.fileno())


def check_summary(summary: Any, path: str) -> dict[str, Any]:
    """Validate a summary against :data:`SUMMARY_FIELDS`; raise a ValueError naming the file and the key.

    :param summary: the parsed ``summary.json``
    :param path: its file, for the message
    :return: the summary
    """
    if not isinstance(summary, dict):
        raise ValueError(f"{path}: a run summary is a JSON object, got {type(summary).__name__}.")
    summary = rename_counters(summary)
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

    def holds_results(self) -> bool:
        """Whether the directory holds anything a run writes."""
        return any(os.path.exists(self.file(name)) for name in RUN_OUTPUTS) or self.complete_checkpoint() is not None

    def clear(self) -> None:
        """Remove everything a run writes (``--overwrite``)."""
        os.makedirs(self.path, exist_ok=True)
        for name in os.listdir(self.path):
            if name.startswith(TENSORBOARD_PREFIX) or name == FINAL_MODEL_TMP_FILE:
                os.remove(self.file(name))
        for name in RUN_OUTPUTS:
            path = self.file(name)
            for candidate in (path, f"{path}.tmp", f"{path}.old"):
                if os.path.isdir(candidate):
                    shutil.rmtree(candidate)
                elif os.path.exists(candidate):
                    os.remove(candidate)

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

    def write_checkpoint(self, write_files: Callable[[str], Iterable[str]], meta: dict[str, Any]) -> None:
        """Write a checkpoint and swap it in for the previous one.

        :param write_files: writes the checkpoint's files into the directory it is given and returns their names
        :param meta: the checkpoint's metadata (``timesteps``, ``wall_seconds``, ``counters``, ``config``)
        """
        target = self.checkpoint
        tmp, old = f"{target}.tmp", f"{target}.old"
        shutil.rmtree(tmp, ignore_errors=True)
        os.makedirs(tmp)
        names = list(write_files(tmp))
        for name in names:
            fsync_file(os.path.join(tmp, name))
        sizes = {name: os.path.getsize(os.path.join(tmp, name)) for name in names}
        # meta.json comes last and lists every file: its presence and the sizes make the checkpoint complete.
        atomic_write_json(os.path.join(tmp, META_FILE), {**meta, "files": sizes})
        shutil.rmtree(old, ignore_errors=True)
        if os.path.exists(target):
            os.rename(target, old)
        os.rename(tmp, target)
        fsync_dir(self.path)
        shutil.rmtree(old, ignore_errors=True)

    @staticmethod
    def checkpoint_problem(directory: str) -> str | None:
        """Why ``directory`` is not a complete checkpoint, or None when it is."""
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
        for name, size in files.items():
            path = os.path.join(directory, name)
            if not os.path.exists(path):
                return f"{name} is missing"
            if os.path.getsize(path) != size:
                return f"{name} has {os.path.getsize(path)} bytes, not the {size} it was written with"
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


def _csv_value(key: str, value: Any) -> Any:
    # Integers stay integers in the file (timesteps), as the rows were always written.
    return int(value) if key == "timesteps" else value
