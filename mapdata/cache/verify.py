"""Integrity check of a cache directory: checksums, row counts, ids, order, stray files."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from mapdata.cache.durable import sha256_file
from mapdata.cache.finite import first_non_finite
from mapdata.cache.manifest import MANIFEST_NAME, Manifest, shard_index


@dataclass
class VerifyReport:
    """What `verify_cache` checked, and every problem it found (empty when the cache is sound)."""

    shards: int = 0
    rows: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def verify_cache(path: str | Path) -> VerifyReport:
    """Recompute every shard's sha256 and row count and decode every page (checksums on).

    Also checks first/last sample ids, finite instance coordinates (polylines and points),
    row order (scene_id, timestamp_ns) inside each shard, sample ids unique across shards, and
    shard files the manifest does not list (a glob such as DuckDB's `part-*.parquet` would
    read them). Raises InputError if the manifest itself cannot be read.
    """
    root = Path(path)
    manifest = Manifest.load(root / MANIFEST_NAME)
    report = VerifyReport()
    seen: dict[str, str] = {}
    for info in manifest.shards:
        shard = root / info.file
        report.shards += 1
        if not shard.is_file():
            report.problems.append(f"{shard}: missing (listed in the manifest)")
            continue
        digest = sha256_file(shard)
        if digest != info.sha256:
            report.problems.append(
                f"{shard}: sha256 {digest} != manifest {info.sha256} (file changed or corrupt)"
            )
        try:
            # Every column: decoding each page is what verifies its checksum.
            table = pq.ParquetFile(shard, page_checksum_verification=True).read(use_threads=False)
        except (OSError, pa.ArrowException) as error:
            report.problems.append(f"{shard}: unreadable: {error}")
            continue
        if table.num_rows != info.num_rows:
            report.problems.append(
                f"{shard}: {table.num_rows} rows, the manifest says {info.num_rows}"
            )
        report.rows += table.num_rows
        ids = table.column("sample_id").to_pylist()
        if ids and (ids[0], ids[-1]) != (info.first_sample_id, info.last_sample_id):
            report.problems.append(f"{shard}: first/last sample_id differ from the manifest")
        bad = first_non_finite(table)
        if bad is not None:
            report.problems.append(f"{shard} [{ids[bad.row]}]: {bad.problem()}")
        keys = list(
            zip(
                table.column("scene_id").to_pylist(),
                table.column("timestamp_ns").to_pylist(),
                ids,
                strict=True,
            )
        )
        if keys != sorted(keys):
            report.problems.append(f"{shard}: rows not sorted by (scene_id, timestamp_ns)")
        for sample_id in ids:
            if sample_id in seen:
                report.problems.append(f"{shard}: sample {sample_id} also in {seen[sample_id]}")
            seen[sample_id] = info.file
    listed = [info.file for info in manifest.shards]
    for entry in sorted(root.iterdir()):
        if shard_index(entry.name) is not None and entry.name not in listed:
            report.problems.append(f"{entry}: shard file not listed in the manifest")
    if report.rows != manifest.num_samples and not report.problems:
        report.problems.append(f"{root}: {report.rows} rows, manifest says {manifest.num_samples}")
    return report
