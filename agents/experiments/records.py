"""Finished results on disk, for resuming: JSON-lines files in which every line is one record and
carries the settings of the run that wrote it. The one reader and writer of ``roundabout
reproduce`` (``encounters_EGO.jsonl``) and ``roundabout tournament`` (``pairings.jsonl``).

How a rerun decides what to keep (:meth:`RecordFile.load`):

* A line that is not a complete, valid record (cut short by an interruption, not JSON, not an
  object, lacking a field) is dropped with a warning, and the file is rewritten without it
  before anything is appended, so a new record never lands on a torn line.
* A valid record whose settings differ from this run's (policy names, episodes, seed, config
  hash, package version, opponent, ...) stops the run with :class:`StaleResultsError`, naming the
  file, the line and the setting: results of different runs are never mixed. ``overwrite=True``
  (the commands' ``--overwrite``) deletes the file first and starts afresh.
* Two valid records of one key (a seed twice: two runs appended to one file, or a line copied
  by hand) are never both counted. Identical ones are kept once, with a warning naming the key,
  and the file is rewritten without the copy; records of one key that differ (another outcome)
  stop the run with :class:`DuplicateRecordError`, naming the key and the lines, since which one
  is right cannot be told.
* Every other record is kept and its work is not done again.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Hashable
from pathlib import Path

from agents.errors import UsageError


class StaleResultsError(UsageError):
    """A results file holds records of a run with other settings."""


class DuplicateRecordError(UsageError):
    """A results file holds two different records of one key."""


class RecordFile:
    """One JSON-lines results file.

    Args:
        path: the file (created on the first append).
        settings: the run's settings; written into every record as ``record["settings"]`` and
            compared with those of every record read.
        key: a record's key (a seed, a pairing), one record per key; it raises KeyError,
            TypeError or ValueError for a record that is incomplete.
        overwrite: delete the file now, so that nothing of an earlier run is kept.
        key_name: what a key is, for the messages ("seed", "pairing").
    """

    def __init__(
        self,
        path: str | Path,
        settings: dict,
        key: Callable[[dict], Hashable],
        overwrite: bool = False,
        key_name: str = "key",
    ):
        self.path = Path(path)
        self.settings = dict(settings)
        self.key = key
        self.key_name = key_name
        if overwrite:
            self.path.unlink(missing_ok=True)

    def load(self) -> dict:
        """Key -> record of the file's valid records (see the module docstring for the rules)."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        records, lines, kept, dropped, copies = {}, {}, [], [], []
        for number, line in enumerate(data.decode("utf-8", errors="replace").splitlines(), start=1):
            record, key = self._parse(line)
            if record is None:
                dropped.append(number)
                continue
            self._check_settings(record, number)
            if key in records:
                if record != records[key]:
                    raise DuplicateRecordError(
                        f"{self.path} holds two different records of {self.key_name} {key!r} (lines "
                        f"{lines[key]} and {number}; two runs wrote to this file?); delete the wrong line, "
                        "or rerun with --overwrite (overwrite=True) to start afresh"
                    )
                copies.append((key, number))
                continue
            records[key], lines[key] = record, number
            kept.append(line)
        if dropped or copies or (data and not data.endswith(b"\n")):
            if dropped:
                warnings.warn(
                    f"{self.path}: dropped line(s) {dropped}, which are not complete records (an interrupted "
                    "write?); their work is done again",
                    stacklevel=2,
                )
            for key, number in copies:
                warnings.warn(
                    f"{self.path}: line {number} repeats the record of {self.key_name} {key!r} (line "
                    f"{lines[key]}); it is counted once and the copy dropped",
                    stacklevel=2,
                )
            self._rewrite(kept)
        return records

    def append(self, record: dict) -> dict:
        """Write ``record`` with the run's settings as one line (flushed to disk); returns it as written."""
        record = {**record, "settings": self.settings}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as handle:
            handle.write(json.dumps(record) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        return record

    def _parse(self, line: str) -> tuple[dict | None, Hashable]:
        """(record, key) of a line, or (None, None) if it is not a complete record."""
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or not isinstance(record.get("settings"), dict):
                return None, None
            key = self.key(record)
            hash(key)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            return None, None
        return record, key

    def _check_settings(self, record: dict, number: int) -> None:
        found = record["settings"]
        for name in sorted(set(found) | set(self.settings)):
            if found.get(name) != self.settings.get(name):
                raise StaleResultsError(
                    f"{self.path} line {number} holds results of another run ({name}: {found.get(name)!r} in "
                    "the file, "
                    f"{self.settings.get(name)!r} now); results of different runs are never mixed: rerun "
                    "with "
                    "--overwrite (overwrite=True) to delete them and start afresh, or choose another output "
                    "directory"
                )

    def _rewrite(self, lines: list[str]) -> None:
        temporary = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        temporary.write_text("".join(line + "\n" for line in lines))
        os.replace(temporary, self.path)
