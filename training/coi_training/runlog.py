"""The trainers' ``log.csv``: appended to while training, cut back to the checkpoint's step on
resume, so a resumed run's curve has no rows twice."""

from __future__ import annotations

import csv
from pathlib import Path


def open_log(path: Path, header: list[str], resumed_at: int):
    """A csv writer on ``path`` (first column: step) holding only rows up to ``resumed_at``."""
    kept = []
    if path.exists() and resumed_at > 0:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        kept = [r for r in rows[1:] if r and int(r[0]) <= resumed_at]
    f = open(path, "w", newline="")
    writer = csv.writer(f)
    writer.writerow(header)
    writer.writerows(kept)
    f.flush()
    return f, writer
