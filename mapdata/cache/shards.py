"""One shard file: written complete and atomically (`write_shard`), and its index read back.

The Ray executor's tasks call `write_shard` with shard names the driver hands out (see
docs/cache.md, "Concurrent writers"); `CacheWriter` calls it for each buffered shard.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from mapdata.cache.durable import fsync_file, publish_no_clobber, sha256_file
from mapdata.cache.manifest import ShardInfo, shard_index
from mapdata.cache.schema import FORMAT_VERSION, check_sample, samples_to_table
from mapdata.errors import InputError
from mapdata.types import GTConfig, MapSample

# Rows per Parquet row group: the unit a random access (so a shuffled DataLoader) decodes.
# 4 rows: ~1 ms CPU per row-group read, ~450 bytes/sample of footer (docs/cache.md).
DEFAULT_ROW_GROUP_SIZE = 4
_DICTIONARY_COLUMNS = [
    "dataset",
    "split",
    "scene_id",
    "location",
    "cameras.list.element.name",
    "cameras.list.element.width",
    "cameras.list.element.height",
]
# zstd level 9 with plain float encoding: smaller than byte-stream-split for interleaved
# x, y, z of different magnitudes (measured with scripts/bench_cache.py); reads are as fast.
ZSTD_LEVEL = 9


def shard_tmp_path(path: Path) -> Path:
    """The temporary name `write_shard` writes `path` under in this process."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _rows_in_order(table: pa.Table) -> pa.Table:
    """The table's rows sorted by (scene_id, timestamp_ns, sample_id), the order of a shard
    (the same key as `mapdata.run.types.sample_order`); the table itself when they already
    are (a converter's samples arrive in that order)."""
    keys = list(
        zip(
            table.column("scene_id").to_pylist(),
            table.column("timestamp_ns").to_pylist(),
            table.column("sample_id").to_pylist(),
            strict=True,
        )
    )
    order = sorted(range(len(keys)), key=keys.__getitem__)
    if all(i == j for i, j in enumerate(order)):
        return table
    return table.take(order)


def write_table(path: str | Path, table: pa.Table, row_group_size: int) -> None:
    """Write a shard table with the cache's encodings (zstd, dictionary-encoded categorical
    strings, page checksums)."""
    metadata = dict(table.schema.metadata or {})
    metadata[b"mapdata.format_version"] = str(FORMAT_VERSION).encode()
    pq.write_table(
        table.replace_schema_metadata(metadata),
        path,
        row_group_size=row_group_size,
        compression="zstd",
        compression_level=ZSTD_LEVEL,
        use_dictionary=_DICTIONARY_COLUMNS,
        write_page_checksum=True,
        write_statistics=["sample_id", "scene_id", "timestamp_ns"],
    )


def write_shard(
    path: str | Path,
    samples: Sequence[MapSample],
    config: GTConfig,
    *,
    row_group_size: int = DEFAULT_ROW_GROUP_SIZE,
) -> ShardInfo:
    """Write one complete shard of these samples (checked against the schema first)
    atomically and return its manifest entry; see `write_table_shard`."""
    path = Path(path)
    _check_shard(path, len(samples))
    for sample in samples:
        check_sample(sample, config, path)
    return write_table_shard(path, samples_to_table(samples, config), row_group_size)


def _check_shard(path: Path, num_rows: int) -> None:
    if not num_rows:
        raise ValueError(f"{path}: a shard needs at least one sample")
    if shard_index(path.name) is None:
        raise ValueError(f"{path}: shard names must look like part-NNNNN.parquet")


def write_table_shard(
    path: str | Path, table: pa.Table, row_group_size: int = DEFAULT_ROW_GROUP_SIZE
) -> ShardInfo:
    """Write one complete shard from rows of the shard schema (checked samples, as
    `samples_to_table` makes them) atomically and return its manifest entry.

    Rows are sorted by (scene_id, timestamp_ns, sample_id): the bytes depend on the rows
    only, not on their arrival order or on how the table is chunked. The file appears under
    `path` only when complete; an existing file is never replaced (InputError instead).
    """
    path = Path(path)
    _check_shard(path, table.num_rows)
    rows = _rows_in_order(table)
    ids = rows.column("sample_id").to_pylist()
    if len(set(ids)) != len(ids):
        raise InputError(path, None, "the same sample_id occurs twice in one shard")
    tmp = shard_tmp_path(path)
    write_table(tmp, rows, row_group_size)
    fsync_file(tmp)
    info = ShardInfo(
        file=path.name,
        num_rows=len(ids),
        sha256=sha256_file(tmp),
        first_sample_id=ids[0],
        last_sample_id=ids[-1],
        num_bytes=tmp.stat().st_size,
    )
    publish_no_clobber(tmp, path)
    return info


def read_shard_index(path: Path, info: ShardInfo) -> pa.Table:
    """The sample_id and scene_id columns of a listed shard, checked against the manifest."""
    try:
        table = pq.read_table(path, columns=["sample_id", "scene_id"])
    except FileNotFoundError:
        raise InputError(path, None, "shard listed in the manifest is missing") from None
    except (OSError, pa.ArrowException) as error:
        raise InputError(path, None, f"unreadable (truncated or corrupt?): {error}") from error
    if table.num_rows != info.num_rows:
        raise InputError(
            path, None, f"shard has {table.num_rows} rows, the manifest says {info.num_rows}"
        )
    return table
