"""Comparing the settings a resumable store (a journal, a cache manifest) was written with to this
run's, and saying how they differ in one line."""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping
from typing import Any


class SettingsMismatchError(ValueError):
    """A resumable store (a journal, a manifest) was written with other settings than this run's."""


def settings_differences(
    stored: dict[str, Any], requested: dict[str, Any], unordered: Collection[str] = ()
) -> dict[str, tuple[Any, Any]]:
    """The entries on which two settings mappings disagree -> {key: (stored, requested)}. The lists
    of the `unordered` entries are compared as sets (methods given in another order are the same run)."""

    def comparable(key: str, value: Any) -> Any:
        if key in unordered and isinstance(value, list):
            return sorted(set(map(json.dumps, value)))
        return value

    return {
        key: (stored.get(key), requested.get(key))
        for key in sorted(set(stored) | set(requested))
        if comparable(key, stored.get(key)) != comparable(key, requested.get(key))
    }


def describe_differences(differences: dict[str, tuple[Any, Any]], limit: int = 300) -> str:
    """'key: stored X, now Y; ...' with each value cut to `limit` characters."""

    def short(value: Any) -> str:
        text = repr(value)
        return text if len(text) <= limit else text[:limit] + "..."

    return "; ".join(f"{key}: stored {short(a)}, now {short(b)}" for key, (a, b) in differences.items())


def checked_dataclass(cls: type, values: Mapping[str, Any] | None, where: str) -> Any:
    """A dataclass of `cls` from a config mapping, unknown keys refused by name (`where` is the
    config key the mapping sits at, e.g. "odometry.check")."""
    import dataclasses

    values = dict(values or {})
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - fields)
    if unknown:
        raise ValueError(f"{where}: unknown settings {unknown}; expected some of {sorted(fields)}")
    try:
        return cls(**values)
    except ValueError as error:  # a settings class names its own field; the config key goes in front
        raise ValueError(f"{where}.{error}") from error
