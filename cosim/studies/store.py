"""A campaign's results as a durable store: one SQLite file, one transaction per finished run.

SQLite (standard library) gives what a CSV appended row by row cannot: a row is wholly there or
absent after SIGKILL or a full disk (the journal rolls an interrupted write back), a run is looked
up by (sample, law) without parsing text, and the campaign's identity is kept beside its rows so an
edited campaign cannot be mixed into them. ``results.csv`` is an export, written whole or not at all.
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
from pathlib import Path

from ..results import OutputError, write_atomically

FILE = "results.sqlite"
FIXED = ["sample", "law", "status", "error", "previous_error", "wall_s"]


class IdentityError(ValueError):
    """The folder holds a different campaign; the message says what differs."""


def _describe(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    text = " ".join(text.split())
    return text if len(text) <= 60 else text[:57] + "..."


class Store:
    """The rows of one campaign in ``folder/results.sqlite``."""

    def __init__(self, folder: str | Path, identity: dict | None = None, restart: bool = False):
        """Open (creating, with ``identity``) the store. An existing store must hold the same identity,
        unless ``restart`` clears it first. Without ``identity`` the store is opened read-only."""
        self.folder = Path(folder)
        self.path = self.folder / FILE
        if identity is None and not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no campaign results here")
        try:
            if identity is not None:
                self.folder.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(self.path if identity is not None else f"file:{self.path}?mode=ro", uri=True,
                                      timeout=30.0)
            with self.db:
                self.db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
                self.db.execute("CREATE TABLE IF NOT EXISTS runs (sample INTEGER NOT NULL, law TEXT NOT NULL, "
                                "status TEXT NOT NULL, data TEXT NOT NULL, PRIMARY KEY (sample, law))")
        except sqlite3.Error as err:
            raise OutputError(f"cannot open {self.path}: {err}") from None
        if identity is None:
            return
        held = self.meta("identity")
        if held is not None and held != identity:
            if not restart:
                raise IdentityError(self._difference(held, identity))
            self._write("DELETE FROM runs")
        if held is None or restart:
            self._write("INSERT OR REPLACE INTO meta VALUES ('identity', ?)", (json.dumps(identity),))

    def _difference(self, held: dict, new: dict) -> str:
        changed = [f"{k}: {_describe(held.get(k))} -> {_describe(new.get(k))}" for k in sorted(set(held) | set(new))
                   if held.get(k) != new.get(k)]
        return (f"{self.folder} holds the results of a different campaign; changed since: " + "; ".join(changed) +
                ". Choose another --out, or pass --restart to discard the results there")

    def _write(self, sql: str, args=()) -> None:
        try:
            with self.db:
                self.db.execute(sql, args)
        except sqlite3.Error as err:
            raise OutputError(f"cannot write {self.path}: {err}") from None

    def meta(self, key: str):
        row = self.db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return json.loads(row[0]) if row else None

    def set_meta(self, key: str, value) -> None:
        self._write("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def add(self, row: dict) -> None:
        """Commit one finished run: afterwards it is there, whatever happens to the process."""
        self._write("INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?)",
                    (int(row["sample"]), row["law"], row["status"], json.dumps(row)))

    def rows(self, samples: int | None = None) -> list[dict]:
        """Every run (of the first ``samples`` samples), ordered by sample and law."""
        query = "SELECT data FROM runs" + (" WHERE sample < ?" if samples is not None else "") + \
                " ORDER BY sample, law"
        return [json.loads(d) for (d,) in self.db.execute(query, () if samples is None else (samples,))]

    def count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def export_csv(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """``rows`` as CSV with ``columns``, written atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return write_atomically(path, buffer.getvalue())
