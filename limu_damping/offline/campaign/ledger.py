"""The ledger of finished runs: ``DIR/runs.jsonl``, one JSON record per line, appended as each run
finishes (flushed and fsynced), read back on resume.

Only the campaign's client writes it. A line cut short by a kill is ignored when read (and the run it
belonged to is simply redone); a key recorded twice keeps its last record (a retried failure).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ['Ledger']


class Ledger:
    """Append-only record of finished runs, keyed by the run's hash."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """``key -> record`` of every complete line."""
        records: dict[str, dict] = {}
        if not self.path.exists():
            return records
        with self.path.open('rb') as f:
            for line in f:
                if not line.endswith(b'\n'):
                    break                           # torn last line: the run is not finished
                try:
                    rec = json.loads(line)
                except ValueError:
                    continue
                if isinstance(rec, dict) and isinstance(rec.get('key'), str):
                    records[rec['key']] = rec
        return records

    def append(self, record: dict) -> None:
        """Add one finished run, durable before this returns."""
        line = json.dumps(record, sort_keys=True, separators=(',', ':')) + '\n'
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._drop_torn_tail()
        with self.path.open('ab') as f:
            f.write(line.encode())
            f.flush()
            os.fsync(f.fileno())

    def _drop_torn_tail(self) -> None:
        """Cut a partial last line (left by a kill mid-write) so the next record starts a line."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            return
        with self.path.open('rb+') as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) == b'\n':
                return
            f.seek(0)
            data = f.read()
            f.truncate(data.rfind(b'\n') + 1)
