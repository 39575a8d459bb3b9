"""Results on disk: time series as CSV with named columns (exact round trip), and summary.json."""

from __future__ import annotations

import io
import json
import os
from contextlib import suppress
from pathlib import Path

import numpy as np

from .errors import CosimError

FLOAT_FORMAT = "%.17g"  # enough digits that reading back gives the same double; the live stream prints the same


class OutputError(CosimError, OSError):
    """Results could not be written; the message names the path."""


def write_atomically(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all (a temporary file renamed over it): a full disk
    or a read-only folder leaves no truncated file that looks like a result."""
    path = Path(path)
    staged = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staged.write_text(text)
        staged.replace(path)
    except OSError as err:
        with suppress(OSError):  # it may never have been made
            staged.unlink()
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from None
    return path


def write_csv(data: np.ndarray, path: str | Path) -> Path:
    """Named columns, 17 significant digits: reading back gives the same doubles, bit for bit."""
    table = np.column_stack([data[n] for n in data.dtype.names])
    buffer = io.StringIO()
    np.savetxt(buffer, table, fmt=FLOAT_FORMAT, delimiter=",", header=",".join(data.dtype.names), comments="")
    return write_atomically(path, buffer.getvalue())


def read_csv(path: str | Path) -> np.ndarray:
    path = Path(path)
    with path.open() as f:
        names = f.readline().strip().split(",")
        rows = f.read()
    # a log with no row (a header only) is read as one, not as a table of the wrong width
    table = np.loadtxt(io.StringIO(rows), delimiter=",", ndmin=2) if rows.strip() else np.empty((0, len(names)))
    data = np.empty(len(table), dtype=[(n, "f8") for n in names])
    for i, n in enumerate(names):
        data[n] = table[:, i]
    return data


def read_summary(out: str | Path) -> dict:
    path = Path(out) / "summary.json"
    return json.loads(path.read_text()) if path.exists() else {}


def update_summary(out: str | Path, scenario: str, law: str, entry: dict) -> Path:
    """Add one run to summary.json (scenario -> law -> metric -> DOF), keeping earlier runs."""
    summary = read_summary(out)
    summary.setdefault(scenario, {})[law] = entry
    return write_atomically(Path(out) / "summary.json", json.dumps(summary, indent=2) + "\n")
