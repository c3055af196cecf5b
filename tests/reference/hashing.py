"""The data hash of a cache: its data columns, row by row in cache order, type and values.

The hashes cover the data columns (docs/design.md, "Cache format"), not the Parquet bytes or the
manifest, so a format-version bump that only adds columns or metadata keeps them.
`without_classes_from` drops instances of the higher class ids (and their mask channels), so a
four-class cache can be compared with a three-class one.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

DATA_COLUMNS = (
    "sample_id",
    "dataset",
    "split",
    "scene_id",
    "location",
    "timestamp_ns",
    "ego2global",
    "lidar2ego",
    "cameras",
    "instance_class",
    "instance_closed",
    "instance_polyline",
    "instance_points",
    "mask",
)


def _hash_array(digest: hashlib._Hash, array: pa.Array) -> None:
    """Feed one Arrow array into `digest`: its type, validity, offsets and values, recursively."""
    digest.update(str(array.type).encode())
    digest.update(np.asarray(array.is_null()).tobytes())
    kind = array.type
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        offsets = np.asarray(array.offsets, dtype=np.int64)
        digest.update((offsets - offsets[0]).tobytes())
        _hash_array(digest, array.values[offsets[0] : offsets[-1]])
    elif pa.types.is_fixed_size_list(kind):
        _hash_array(digest, array.flatten())
    elif pa.types.is_struct(kind):
        for index in range(kind.num_fields):
            digest.update(kind.field(index).name.encode())
            _hash_array(digest, array.field(index))
    elif pa.types.is_string(kind) or pa.types.is_binary(kind):
        for value in array.to_pylist():
            data = value.encode() if isinstance(value, str) else (value or b"")
            digest.update(len(data).to_bytes(8, "little") + data)
    else:
        digest.update(np.asarray(array.to_numpy(zero_copy_only=False)).tobytes())


def read_cache_table(cache_dir: Path, columns: tuple[str, ...] = DATA_COLUMNS) -> pa.Table:
    """The named columns of all shards, in the manifest's order."""
    manifest = json.loads((cache_dir / "manifest.json").read_text())
    tables = [
        pq.read_table(cache_dir / s["file"], columns=list(columns)) for s in manifest["shards"]
    ]
    return pa.concat_tables(tables)


def cache_data_hash(cache_dir: Path, columns: tuple[str, ...] = DATA_COLUMNS) -> str:
    """sha256 of the named columns over all shards in the manifest's order (so independent of
    how the rows are split into shards and row groups)."""
    return table_data_hash(read_cache_table(cache_dir, columns), columns)


def table_data_hash(table: pa.Table, columns: tuple[str, ...] = DATA_COLUMNS) -> str:
    """sha256 of the named columns of a table, column by column."""
    digest = hashlib.sha256()
    for name in columns:
        digest.update(name.encode())
        _hash_array(digest, table.column(name).combine_chunks())
    return digest.hexdigest()


_INSTANCE_COLUMNS = ("instance_class", "instance_closed", "instance_polyline", "instance_points")


def without_classes_from(
    table: pa.Table, first_dropped: int, mask_shape: tuple[int, int, int]
) -> pa.Table:
    """The table with instances of class >= `first_dropped` removed and the mask cut to the
    channels below it (`mask_shape` is the stored [C, H, W])."""
    classes = table.column("instance_class").to_pylist()
    keep = [[c < first_dropped for c in row] for row in classes]
    columns = {}
    for name in table.column_names:
        column = table.column(name)
        if name in _INSTANCE_COLUMNS:
            rows = column.to_pylist()
            kept = [
                [v for v, k in zip(row, flags, strict=True) if k]
                for row, flags in zip(rows, keep, strict=True)
            ]
            columns[name] = pa.array(kept, type=column.type)
        elif name == "mask":
            channels, height, width = mask_shape
            size = channels * height * width
            cut = []
            for packed in column.to_pylist():
                bits = np.unpackbits(np.frombuffer(packed, np.uint8), count=size)
                cut.append(np.packbits(bits[: first_dropped * height * width]).tobytes())
            columns[name] = pa.array(cut, type=column.type)
        else:
            columns[name] = column.combine_chunks()
    return pa.table(columns)
