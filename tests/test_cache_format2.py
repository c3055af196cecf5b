"""Cache format 2: the export columns round-trip, and caches of format 1 stay readable."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from mapdata.cache.format2 import FORMAT_2_COLUMNS
from mapdata.cache.format3 import FORMAT_3_COLUMNS
from mapdata.cache.reader import MapCache
from mapdata.cache.schema import FORMAT_VERSION, check_sample
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample

CONFIG = GTConfig(roi=(-20.0, -10.0, 20.0, 10.0), num_points=5, resolution=1.0)


def _with_export_fields(samples: list[MapSample]) -> list[MapSample]:
    """The samples with every format-2 field set (camera pose = a shifted sample pose)."""
    out = []
    for k, sample in enumerate(samples):
        pose = sample.ego2global.copy()
        pose[0, 3] += 0.25
        cameras = [
            replace(camera, ego2global=pose + j, token=f"sd-{k}-{j}")
            for j, camera in enumerate(sample.cameras)
        ]
        out.append(
            replace(
                sample,
                cameras=cameras,
                lidar_path=f"lidar/{sample.timestamp_ns}.bin",
                prev_sample_id=samples[k - 1].sample_id if k else "",
                next_sample_id=samples[k + 1].sample_id if k + 1 < len(samples) else "",
            )
        )
    return out


def _write(out: Path, samples: list[MapSample]) -> None:
    with CacheWriter(out, CONFIG, "synthetic", "val", shard_size=4, row_group_size=2) as writer:
        for sample in samples:
            writer.add(sample)


def _downgrade_to_format_1(cache_dir: Path) -> None:
    """Rewrite every shard without the format-2 columns (same row groups) and the manifest
    as format 1, checksums updated: what mapdata before format 2 wrote."""
    manifest_path = cache_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    for shard in manifest["shards"]:
        path = cache_dir / shard["file"]
        parquet = pq.ParquetFile(path)
        sizes = [parquet.metadata.row_group(g).num_rows for g in range(parquet.num_row_groups)]
        table = parquet.read()
        table = table.drop_columns(list(FORMAT_2_COLUMNS + FORMAT_3_COLUMNS))
        metadata = dict(table.schema.metadata or {})
        metadata[b"mapdata.format_version"] = b"1"
        table = table.replace_schema_metadata(metadata)
        with pq.ParquetWriter(path, table.schema) as writer:
            start = 0
            for size in sizes:
                writer.write_table(table.slice(start, size))
                start += size
        shard["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
        shard["num_bytes"] = path.stat().st_size
    manifest["format_version"] = 1
    manifest_path.write_text(json.dumps(manifest))


def test_export_fields_round_trip(tmp_path: Path) -> None:
    samples = _with_export_fields(synthetic_samples(6, CONFIG, samples_per_scene=3))
    _write(tmp_path / "c", samples)
    cache = MapCache(tmp_path / "c")
    assert cache.manifest["format_version"] == FORMAT_VERSION
    for want in samples:
        got = cache.get(want.sample_id)
        assert got.lidar_path == want.lidar_path
        assert (got.prev_sample_id, got.next_sample_id) == (
            want.prev_sample_id,
            want.next_sample_id,
        )
        assert [c.token for c in got.cameras] == [c.token for c in want.cameras]
        for a, b in zip(got.cameras, want.cameras, strict=True):
            assert np.array_equal(a.ego2global, b.ego2global)
    table = cache.read_columns(["sample_id", "camera_ego2global", "lidar_path"])
    assert table.column("camera_ego2global").null_count == 0
    assert table.column("lidar_path").to_pylist() == [
        cache.get(i).lidar_path for i in table.column("sample_id").to_pylist()
    ]


def test_samples_without_export_fields_store_nulls(tmp_path: Path) -> None:
    samples = synthetic_samples(3, CONFIG)
    _write(tmp_path / "c", samples)
    cache = MapCache(tmp_path / "c")
    got = cache[0]
    assert got.lidar_path is None and got.prev_sample_id is None and got.next_sample_id is None
    assert got.cameras and all(c.ego2global is None and c.token is None for c in got.cameras)
    table = cache.read_columns(["camera_ego2global", "camera_token"])
    assert table.column("camera_ego2global").null_count == 3


def test_format_1_cache_reads_with_none_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "old"
    samples = _with_export_fields(synthetic_samples(8, CONFIG, samples_per_scene=4))
    _write(out, samples[:5])
    before = {s.sample_id: s for s in MapCache(out, with_mask=True)}
    _downgrade_to_format_1(out)
    old = MapCache(out, with_mask=True)
    assert old.manifest["format_version"] == 1
    for sample in old:
        want = before[sample.sample_id]
        assert sample.lidar_path is None and sample.next_sample_id is None
        assert all(c.ego2global is None and c.token is None for c in sample.cameras)
        assert np.array_equal(sample.instance_points, want.instance_points)
        assert np.array_equal(sample.mask, want.mask)
        assert [c.path for c in sample.cameras] == [c.path for c in want.cameras]
    assert len(old.read_batch([0, 4, 2])) == 3
    # A writer of this mapdata resumes it: old rows read null, new rows carry the fields.
    _write(out, samples)
    mixed = MapCache(out)
    assert len(mixed) == 8
    assert mixed.manifest["format_version"] == 1  # the oldest shard's format
    table = mixed.read_columns(["sample_id", "lidar_path"])
    ids, lidar_paths = (table.column(n).to_pylist() for n in ("sample_id", "lidar_path"))
    paths = dict(zip(ids, lidar_paths, strict=True))
    assert [paths[s.sample_id] for s in samples] == [None] * 5 + [s.lidar_path for s in samples[5:]]
    assert mixed.get(samples[6].sample_id).cameras[0].token == "sd-6-0"


def test_check_sample_refuses_cameras_with_and_without_poses(tmp_path: Path) -> None:
    sample = _with_export_fields(synthetic_samples(1, CONFIG))[0]
    cameras = list(sample.cameras)
    cameras[2] = replace(cameras[2], ego2global=None)
    with pytest.raises(InputError, match=r"cameras\[2\]\.ego2global is None"):
        check_sample(replace(sample, cameras=cameras), CONFIG, "here")
    cameras = [replace(c, token=None) for c in sample.cameras]
    cameras[0] = replace(cameras[0], token="x")
    with pytest.raises(InputError, match=r"cameras\[1\]\.token is None"):
        check_sample(replace(sample, cameras=cameras), CONFIG, "here")
    with pytest.raises(InputError, match="lidar_path must be a str"):
        check_sample(replace(sample, lidar_path=3), CONFIG, "here")  # type: ignore[arg-type]
    bad_pose = [replace(c, ego2global=np.eye(3)) for c in sample.cameras]
    with pytest.raises(InputError, match=r"cameras\[0\]\.ego2global must be \[4, 4\]"):
        check_sample(replace(sample, cameras=bad_pose), CONFIG, "here")
