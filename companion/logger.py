"""Run logs: one CSV row per control tick, flushed as it is written, so that a crash (even
SIGKILL) still leaves every completed row readable; and a JSON event log beside it."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path


class TickLog:
    """CSV with a fixed header; rows are dicts, missing keys become empty cells."""

    def __init__(self, path: str | Path, columns: list[str]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = columns
        self._file = self.path.open("w", newline="", buffering=1)
        self._writer = csv.DictWriter(self._file, columns, extrasaction="ignore")
        self._writer.writeheader()
        self.rows = 0

    def write(self, row: dict) -> None:
        self._writer.writerow({k: _cell(v) for k, v in row.items()})
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class EventLog:
    """JSON lines of discrete events (mode changes, failsafes, errors), flushed per event."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("a", buffering=1)

    def write(self, t: float, kind: str, **details) -> None:
        self._file.write(json.dumps({"t": round(t, 4), "kind": kind, **details}) + "\n")
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def _cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.10g}"  # 0.1 ms of a day-long uptime
    if isinstance(value, bool):
        return int(value)
    return value
