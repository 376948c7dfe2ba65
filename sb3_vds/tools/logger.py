"""SB3's training log of a run, written crash-safe and continued across resumes."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from typing import IO, Any

from stable_baselines3.common.logger import KVWriter, Logger, make_output_format

from sb3_vds.tools.run_dir import PROGRESS_FILE, atomic_write


class RunCSVOutputFormat(KVWriter):
    """``progress.csv`` as SB3's CSV format writes it, but rewritten atomically at every dump.

    SB3's own format appends each row and rewrites the file in place when new keys appear, so that a process
    killed inside a write leaves a half row or a truncated file. This one keeps the rows and replaces the file
    as a whole (:func:`~sb3_vds.tools.run_dir.atomic_write`). On a resumed run, the rows its checkpoint covers are
    kept and rows logged after the checkpoint (by a process stopped before its next one) are dropped: they
    will be redone; a half row of a file from an older version is dropped too.

    :param filename: the CSV file
    :param resumed_at: the checkpoint's step count (``time/total_timesteps``) when the run resumes one, else
        None (a new log replaces any old file)
    """

    def __init__(self, filename: str, resumed_at: int | None = None) -> None:
        self.filename = filename
        self.keys: list[str] = []
        self.rows: list[dict[str, str]] = []
        if resumed_at is not None and os.path.exists(filename):
            with open(filename, newline="") as file:
                reader = csv.reader(file)
                self.keys = next(reader, [])
                complete = [row for row in reader if len(row) == len(self.keys)]
            self.rows = [dict(zip(self.keys, row, strict=True)) for row in complete]
            if "time/total_timesteps" in self.keys:
                # Rows are in step order; one without a step (a dump that recorded none) stays with those before it.
                later = [i for i, row in enumerate(self.rows) if _step(row) is not None and _step(row) > resumed_at]  # type: ignore[operator]
                self.rows = self.rows[: later[0]] if later else self.rows
        self._flush()

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        """Add one row (SB3's ``KVWriter`` interface); new keys become new columns."""
        row: dict[str, str] = {}
        for key, value in sorted(key_values.items()):
            excluded = key_excluded.get(key)
            if excluded is not None and "csv" in excluded:
                continue
            if key not in self.keys:
                self.keys.append(key)
            row[key] = "" if value is None else str(value)
        self.rows.append(row)
        self._flush()

    def _flush(self) -> None:
        def write(file: IO[Any]) -> None:
            if not self.keys:
                return  # nothing logged yet: an empty file, as SB3's
            writer = csv.DictWriter(file, fieldnames=self.keys, lineterminator="\n")
            writer.writeheader()
            writer.writerows(self.rows)

        atomic_write(self.filename, write)

    def close(self) -> None:
        """Nothing to close: the file is complete after every write."""


def _step(row: dict[str, str]) -> float | None:
    try:
        return float(row.get("time/total_timesteps", ""))
    except ValueError:
        return None


def make_logger(log_dir: str, formats: Sequence[str], resumed_at: int | None = None) -> Logger:
    """SB3's logger writing ``formats`` to ``log_dir``; ``"csv"`` is :class:`RunCSVOutputFormat`'s ``progress.csv``.

    :param log_dir: the run's directory
    :param formats: SB3's output format names, e.g. ``["csv", "tensorboard"]``
    :param resumed_at: the checkpoint's step count when the run resumes one, else None (a new log)
    :return: the logger, for ``model.set_logger``
    """
    os.makedirs(log_dir, exist_ok=True)
    outputs: list[KVWriter] = [
        RunCSVOutputFormat(os.path.join(log_dir, PROGRESS_FILE), resumed_at)
        if name == "csv"
        else make_output_format(name, log_dir)
        for name in formats
    ]
    return Logger(log_dir, outputs)
