"""Rows of a benchmark's CSV file in ``benchmarks/results``: shown as they are measured, written in place of the rows
they measure again."""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Hashable, Sequence
from typing import IO, Any

from sb3_vds.tools.run_dir import atomic_write


def show_rows(rows: Sequence[dict[str, Any]], fields: Sequence[str]) -> None:
    """Print each row as ``field=value`` pairs (its command left out), as it is measured.

    :param rows: the rows
    :param fields: the columns, in order
    """
    for row in rows:
        print(", ".join(f"{key}={row[key]}" for key in fields if key != "command"), flush=True)


def replace_rows(
    path: str,
    fields: Sequence[str],
    new: Sequence[dict[str, Any]],
    key: Callable[[dict[str, Any]], Hashable],
    old: Sequence[dict[str, Any]] | None = None,
) -> None:
    """Write ``new`` to the CSV file ``path`` after its rows that measured something else (another ``key``), in one
    atomic rename. A column that an old row lacks is left empty.

    :param path: the file (created if missing)
    :param fields: the columns, in order
    :param new: the rows just measured
    :param key: what a row measured (e.g. its command); old rows with a key of ``new`` are replaced
    :param old: the file's rows as the caller read them (e.g. under renamed columns); None reads them from ``path``
    """
    if old is None:
        old = []
        if os.path.exists(path):
            with open(path, newline="") as file:
                old = list(csv.DictReader(file))
    measured = {key(row) for row in new}
    kept = [row for row in old if key(row) not in measured]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    def write(file: IO[str]) -> None:
        writer = csv.DictWriter(file, fieldnames=list(fields), lineterminator="\n")
        writer.writeheader()
        writer.writerows([*kept, *new])

    atomic_write(path, write)
