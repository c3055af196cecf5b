"""manifest.json: what a cache holds, how it was made, and which shards are complete.

The manifest is the single source of truth: a shard file not listed here is not part of the
cache. It is rewritten atomically (temporary file, fsync, rename) after every shard. It
records the cache's identity (mapdata.cache.identity): dataset/split, GTConfig, source options.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mapdata.cache.durable import fsync_dir, write_all
from mapdata.cache.identity import (
    OVERWRITE_HINT,
    SourceOptions,
    SourceValue,
    accepted_config_hashes,
    check_source_options,
    config_differences,
    source_option_differences,
)
from mapdata.cache.schema import FORMAT_VERSION
from mapdata.errors import InputError
from mapdata.types import GTConfig

MANIFEST_NAME = "manifest.json"
SHARD_PATTERN = re.compile(r"^part-(\d{5,})\.parquet$")


def shard_file_name(index: int) -> str:
    """`part-NNNNN.parquet` (at least five digits)."""
    if index < 0:
        raise ValueError(f"shard index must be >= 0, got {index}")
    return f"part-{index:05d}.parquet"


def shard_index(file_name: str) -> int | None:
    """The index in a shard file name, or None if the name is not a shard's."""
    match = SHARD_PATTERN.match(file_name)
    return int(match.group(1)) if match else None


@dataclass(frozen=True)
class ShardInfo:
    """One complete shard: file name (relative to the cache dir), rows, checksum, id range."""

    file: str
    num_rows: int
    sha256: str
    first_sample_id: str
    last_sample_id: str
    num_bytes: int

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ShardInfo:
        return cls(
            file=str(data["file"]),
            num_rows=int(data["num_rows"]),
            sha256=str(data["sha256"]),
            first_sample_id=str(data["first_sample_id"]),
            last_sample_id=str(data["last_sample_id"]),
            num_bytes=int(data["num_bytes"]),
        )


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass
class Manifest:
    """In-memory manifest; `discards` maps sample_id -> reason so reruns never double count."""

    dataset: str
    split: str
    config: GTConfig
    library_version: str
    versions: dict[str, str] = field(default_factory=dict)
    # None: written before source options were recorded (the first resume records them).
    source_options: SourceOptions | None = None
    shards: list[ShardInfo] = field(default_factory=list)
    discards: dict[str, str] = field(default_factory=dict)
    created_at: str = field(default_factory=_now)
    format_version: int = FORMAT_VERSION
    # The absolute folder the samples' file paths (images, lidar) are relative to, as the
    # last conversion run saw it; metadata for readers of the images, not the identity.
    dataset_root: str | None = None

    @property
    def num_samples(self) -> int:
        return sum(shard.num_rows for shard in self.shards)

    @property
    def discarded(self) -> dict[str, int]:
        """Counts of discarded samples by reason (sorted by reason)."""
        counts: dict[str, int] = {}
        for reason in self.discards.values():
            counts[reason] = counts.get(reason, 0) + 1
        return dict(sorted(counts.items()))

    def next_shard_index(self) -> int:
        """One past the highest shard index listed."""
        indices = [shard_index(s.file) for s in self.shards]
        return max((i for i in indices if i is not None), default=-1) + 1

    def add_shard(self, info: ShardInfo) -> None:
        if any(shard.file == info.file for shard in self.shards):
            raise ValueError(f"shard {info.file} is already listed in the manifest")
        self.shards.append(info)

    def check_same_run(
        self,
        config: GTConfig,
        dataset: str,
        split: str,
        path: str | Path,
        source_options: Mapping[str, SourceValue] | None = None,
    ) -> None:
        """Refuse to add to a cache of another dataset/split, config or source options
        (InputError naming `path`, the manifest, and every differing field). A manifest that
        recorded no source options (older mapdata) takes this run's."""
        if (self.dataset, self.split) != (dataset, split):
            raise InputError(
                path,
                None,
                f"cache holds {self.dataset}/{self.split}, this run writes {dataset}/{split}; "
                f"{OVERWRITE_HINT}",
            )
        if self.config.config_hash != config.config_hash:
            changes = "; ".join(config_differences(self.config, config))
            raise InputError(
                path, None, f"cache was made with another config ({changes}); {OVERWRITE_HINT}"
            )
        options = check_source_options(source_options, path)
        if self.source_options is None:
            self.source_options = options
            return
        changes = source_option_differences(self.source_options, options)
        if changes:
            raise InputError(
                path,
                None,
                f"cache was made with other source options ({'; '.join(changes)}); "
                f"{OVERWRITE_HINT}",
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "dataset": self.dataset,
            "split": self.split,
            "num_samples": self.num_samples,
            "config": self.config.to_dict(),
            "config_hash": self.config.config_hash,
            "raster_shape": list(self.config.raster_shape),
            "source_options": self.source_options,
            "dataset_root": self.dataset_root,
            "library_version": self.library_version,
            "versions": dict(sorted(self.versions.items())),
            "shards": [asdict(shard) for shard in self.shards],
            "discarded": self.discarded,
            "discarded_samples": dict(sorted(self.discards.items())),
            "created_at": self.created_at,
        }

    def save(self, path: str | Path) -> None:
        """Write atomically: a crash leaves either the old or the new manifest, never half."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        write_all(tmp, (json.dumps(self.to_dict(), indent=1) + "\n").encode())
        os.replace(tmp, path)
        fsync_dir(path.parent)

    @classmethod
    def load(cls, path: str | Path) -> Manifest:
        """Read and validate a manifest; every problem is an InputError naming the file."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(path, None, "no manifest.json: not a mapdata cache") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
            raise InputError(path, None, f"unreadable manifest: {error}") from error
        if not isinstance(data, dict):
            raise InputError(path, None, "manifest is not a JSON object")
        version = data.get("format_version")
        if not isinstance(version, int):
            raise InputError(path, None, "manifest has no integer format_version")
        if version > FORMAT_VERSION:
            raise InputError(
                path,
                None,
                f"manifest format_version {version} is newer than this mapdata reads "
                f"(<= {FORMAT_VERSION}); upgrade mapdata",
            )
        try:
            stored_config = dict(data["config"])
            # Manifests of older mapdata hold the read-time `ordering` in their config.
            legacy_ordering = stored_config.pop("ordering", None)
            config = GTConfig.from_dict(stored_config)
            hashes = accepted_config_hashes(config, legacy_ordering)
            manifest = cls(
                dataset=str(data["dataset"]),
                split=str(data["split"]),
                config=config,
                library_version=str(data["library_version"]),
                versions={str(k): str(v) for k, v in data.get("versions", {}).items()},
                source_options=_load_source_options(data.get("source_options"), path),
                shards=[ShardInfo.from_dict(s) for s in data["shards"]],
                discards={str(k): str(v) for k, v in data.get("discarded_samples", {}).items()},
                created_at=str(data["created_at"]),
                format_version=version,
                dataset_root=_load_dataset_root(data.get("dataset_root")),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise InputError(path, None, f"malformed manifest: {error!r}") from error
        if data.get("config_hash") not in hashes:
            raise InputError(
                path, None, "config_hash does not match the stored config (manifest edited?)"
            )
        if data.get("num_samples") != manifest.num_samples:
            raise InputError(
                path,
                None,
                f"num_samples {data.get('num_samples')} != {manifest.num_samples}, "
                "the sum of its shards' rows",
            )
        files = [shard.file for shard in manifest.shards]
        bad = [name for name in files if shard_index(name) is None]
        if bad:
            raise InputError(path, None, f"shard file name {bad[0]!r} is not part-NNNNN.parquet")
        if len(set(files)) != len(files):
            raise InputError(path, None, "a shard is listed twice")
        return manifest


def _load_dataset_root(data: object) -> str | None:
    if data is not None and not isinstance(data, str):
        raise ValueError(f"dataset_root must be a string or null, got {data!r}")
    return data


def _load_source_options(data: object, path: Path) -> SourceOptions | None:
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ValueError(f"source_options must be a JSON object, got {data!r}")
    return check_source_options(data, path)
