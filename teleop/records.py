"""A session's records: the trials table and summary.json, appended one trial at a time.

``OUT/trials.csv`` has one row per finished trial with the fields of a study episode
(:class:`vlink.study.episode.EpisodeResult`, lists and notes as JSON text), and
``OUT/summary.json`` holds ``{"vlink_version", "session", "episodes": [...]}`` like a
study's. Both are rewritten whole, atomically (:mod:`vlink.io`), after each trial: a
session killed at any moment leaves every finished trial on disk and no half-written
file. ``OUT/config.yaml`` is the session's resolved config.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import vlink
from vlink.io import ensure_writable_dir, write_json, write_text
from vlink.study.episode import EpisodeResult


def csv_text(rows: list[dict]) -> str:
    """``rows`` as CSV text (header from the first row; lists and dicts as JSON)."""
    buf = io.StringIO()
    if not rows:
        return ""
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: json.dumps(v) if isinstance(v, list | dict) else v for k, v in r.items()})
    return buf.getvalue()


class TrialRecords:
    """The trials table and summary of one session folder ``out`` (module docstring)."""

    def __init__(self, out: str | os.PathLike[str], session: dict) -> None:
        self.out = ensure_writable_dir(out)
        self.session = session
        self.rows: list[dict] = []
        summary = self.out / "summary.json"
        if summary.exists():  # a session continued in its folder appends to its trials
            self.rows = list(json.loads(summary.read_text(encoding="utf-8"))["episodes"])

    @property
    def table(self) -> Path:
        return self.out / "trials.csv"

    @property
    def summary(self) -> Path:
        return self.out / "summary.json"

    def append(self, result: EpisodeResult, extra: dict | None = None) -> None:
        """Add one finished trial and rewrite both files."""
        row = {**result.to_dict(), **(extra or {})}
        self.rows.append(row)
        write_text(self.table, csv_text(self.rows))
        write_json(
            self.summary,
            {"vlink_version": vlink.__version__, "session": self.session, "episodes": self.rows},
        )
