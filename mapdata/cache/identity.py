"""A cache's identity: its GTConfig (`config_hash`) and its source options, and how they differ.

Source options are the converter options besides GTConfig that change which samples exist or
what they hold (AV2: `frames`, `hz`, `include_failed_logs`; nuScenes: `version`), keyed by
CLI flag name without dashes. Read-time options (`ordering`, `interval`) are not part of it.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path

from mapdata.types import ORDERINGS, GTConfig

SourceValue = str | int | float | bool
SourceOptions = dict[str, SourceValue]
OVERWRITE_HINT = "rerun with --overwrite (CacheWriter overwrite=True) to replace it"


def accepted_config_hashes(config: GTConfig, legacy_ordering: object) -> tuple[str, ...]:
    """The config hash, and for a manifest whose config still holds `ordering` (written by
    mapdata before ordering became a read-time option), the hash computed with it then."""
    if legacy_ordering is None:
        return (config.config_hash,)
    if legacy_ordering not in ORDERINGS:
        raise ValueError(f"config ordering must be one of {ORDERINGS}, got {legacy_ordering!r}")
    legacy = json.dumps(
        {**config.to_dict(), "ordering": legacy_ordering}, sort_keys=True, separators=(",", ":")
    )
    return config.config_hash, hashlib.sha256(legacy.encode()).hexdigest()


def check_source_options(
    options: Mapping[str, SourceValue] | None, where: str | Path
) -> SourceOptions:
    """A copy of `options` sorted by name; ValueError unless names are non-empty strings and
    values finite str/int/float/bool (what JSON keeps exactly)."""
    checked: SourceOptions = {}
    for name, value in sorted((options or {}).items()):
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where}: source option names must be non-empty strings: {name!r}")
        if not isinstance(value, str | int | float | bool) or (
            isinstance(value, float) and not math.isfinite(value)
        ):
            raise ValueError(f"{where}: source option {name!r} has an unsupported value {value!r}")
        checked[name] = value
    return checked


def _shown(value: SourceValue | None) -> str:
    if value is None:
        return "not given"
    return repr(value) if isinstance(value, str) else str(value)


def _same(a: SourceValue | None, b: SourceValue | None) -> bool:
    return isinstance(a, bool) == isinstance(b, bool) and a == b


def source_option_differences(
    old: Mapping[str, SourceValue], new: Mapping[str, SourceValue]
) -> list[str]:
    """`--name: old -> new` for every option that differs ("not given" where absent)."""
    return [
        f"--{name.replace('_', '-')}: {_shown(old.get(name))} -> {_shown(new.get(name))}"
        for name in sorted(set(old) | set(new))
        if not _same(old.get(name), new.get(name))
    ]


def config_differences(old: GTConfig, new: GTConfig) -> list[str]:
    """Human-readable `field: old -> new` for every field that differs."""
    a, b = old.to_dict(), new.to_dict()
    return [f"{key}: {a[key]!r} -> {b[key]!r}" for key in sorted(a) if a[key] != b[key]]
