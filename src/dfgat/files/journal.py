"""The one journal class every resumable job uses, with an explicit policy when it finds another
run's settings."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dfgat.files.atomic import names_file_on_error
from dfgat.files.settings import SettingsMismatchError, describe_differences, settings_differences

# What a resumable store does when it finds another run's settings:
#   refuse     stop with SettingsMismatchError naming the entries that differ (the default);
#   restart    drop what was stored and start again (for work that is cheap to redo);
#   set_aside  the caller moves the earlier outputs away first, then starts again.
MISMATCH_POLICIES = ("refuse", "restart", "set_aside")


class Journal:
    """An append-only JSON-lines file that lets a killed run resume where it stopped: a header line
    holding the run's key (everything that changes the records: settings, inputs, data fingerprints),
    then one line per finished unit of work. A line a kill cut short is dropped (that unit is done
    again); a header with another key is handled by an explicit policy (MISMATCH_POLICIES).

        journal = Journal(folder / "records.jsonl", key, what="evaluation")
        done = journal.resume(on_mismatch="refuse")   # the records of finished units
        with journal.appending() as append:
            append({"pair": [...], ...})               # flushed and synced line by line

    `unordered`: entries of the key whose lists are compared as sets (`settings_differences`).
    `content_hashes`: entries of the key that are content hashes, each with the files it hashes, so
    that a refusal names the file whose content changed.
    """

    def __init__(
        self,
        path: str | Path,
        key: dict[str, Any],
        what: str,
        unordered: Collection[str] = (),
        content_hashes: Mapping[str, Sequence[Path]] | None = None,
    ):
        self.path = Path(path)
        self.key = key
        self.what = what
        self.unordered = unordered
        self.content_hashes = content_hashes or {}
        self._sound_bytes: int | None = None  # length of the header and whole lines, once resumed

    def stored_key(self) -> dict[str, Any] | None:
        """The key in the header, or None when there is no journal (or an empty one)."""
        if not self.path.is_file():
            return None
        with open(self.path, "rb") as handle:
            first = handle.readline()
        if not first.strip():
            return None
        try:
            header = json.loads(first)
        except json.JSONDecodeError:
            return {}  # a header a kill cut short: another key than any run's
        return header.get("key", {}) if isinstance(header, dict) else {}

    def differences(self) -> dict[str, tuple[Any, Any]]:
        """How the stored key differs from this run's ({} when they agree or there is no journal)."""
        stored = self.stored_key()
        if stored is None:
            return {}
        return settings_differences(stored, self.key, self.unordered)

    def _changed_files(self, differences: dict[str, tuple[Any, Any]]) -> str:
        """' (FILE changed since)' for a differing content hash of one file, to name it."""
        named = [
            str(self.content_hashes[entry][0])
            for entry in differences
            if len(self.content_hashes.get(entry, ())) == 1
        ]
        return f"; content changed since: {', '.join(named)}" if named else ""

    def resume(self, on_mismatch: str = "refuse") -> list[dict[str, Any]]:
        """The records of the units an earlier run with the same key finished ([] for a new journal).
        Another key: refuse raises SettingsMismatchError; restart and set_aside start a new journal
        (set_aside expects the caller to have moved the old one away first)."""
        if on_mismatch not in MISMATCH_POLICIES:
            raise ValueError(f"on_mismatch={on_mismatch!r}: expected one of {MISMATCH_POLICIES}")
        differences = self.differences()
        if differences:
            if on_mismatch == "refuse":
                raise SettingsMismatchError(
                    f"{self.path}: this folder holds an {self.what} with other settings "
                    f"({describe_differences(differences)}{self._changed_files(differences)})"
                )
            self.path.unlink()
        records: list[dict[str, Any]] = []
        self._sound_bytes = 0
        if not self.path.is_file() or self.stored_key() is None:
            return records
        with open(self.path, "rb") as handle:
            self._sound_bytes = len(handle.readline())
            for line in handle:
                if not line.endswith(b"\n"):
                    break  # the line a kill cut short: everything before it is sound
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    break
                self._sound_bytes += len(line)
        return records

    @contextmanager
    def appending(self) -> Iterator[Callable[[dict[str, Any]], None]]:
        """A function that appends one record durably; the header is written first for a new
        journal. A kill-cut last line is cut off before appending."""
        if self._sound_bytes is None:
            self.resume("refuse")
        with names_file_on_error(self.path):
            if not self._sound_bytes:
                handle = open(self.path, "w")
                handle.write(json.dumps({"key": self.key}) + "\n")
            else:
                os.truncate(self.path, self._sound_bytes)  # drop a torn last line
                handle = open(self.path, "a")
            with handle:

                def append(record: dict[str, Any]) -> None:
                    with names_file_on_error(self.path):
                        handle.write(json.dumps(record) + "\n")
                        handle.flush()
                        os.fsync(handle.fileno())

                yield append
        self._sound_bytes = None  # what was appended: resume again to read it

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
