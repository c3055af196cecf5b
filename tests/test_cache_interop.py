"""Other tools read the shards directly and agree with MapCache (DuckDB, Polars, pandas)."""

from __future__ import annotations

from pathlib import Path

import duckdb
import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.schema import FORMAT_VERSION
from mapdata.cache.writer import CacheWriter
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = GTConfig()
    out = tmp_path_factory.mktemp("interop") / "cache"
    rng = np.random.default_rng(3)
    samples = []
    for index in range(30):
        counts = tuple(int(c) for c in rng.integers(0, 4, 3))
        samples += synthetic_samples(1, config, seed=index, counts=counts)
        samples[-1].scene_id = f"scene-{index // 10}"
        samples[-1].sample_id = f"s-{index:03d}"
    with CacheWriter(out, config, "synthetic", "val", shard_size=8, row_group_size=3) as writer:
        for sample in samples:
            writer.add(sample)
    return out


def test_duckdb_agrees_with_the_reader(cache_dir: Path) -> None:
    cache = MapCache(cache_dir)
    glob = str(cache_dir / "part-*.parquet")
    [(count, mean_instances, dividers)] = duckdb.sql(
        f"SELECT count(*), avg(len(instance_class)), "
        f"sum(list_count(list_filter(instance_class, lambda c: c = 0))) "
        f"FROM read_parquet('{glob}')"
    ).fetchall()
    samples = list(cache)
    assert count == len(cache) == 30
    assert mean_instances == pytest.approx(np.mean([s.num_instances for s in samples]))
    assert dividers == sum(int((s.instance_class == 0).sum()) for s in samples)
    ids = duckdb.sql(
        f"SELECT sample_id FROM read_parquet('{glob}') ORDER BY scene_id, timestamp_ns"
    ).fetchall()
    assert sorted(i for (i,) in ids) == sorted(cache.sample_ids)


def test_polars_agrees_with_the_reader(cache_dir: Path) -> None:
    cache = MapCache(cache_dir, with_mask=True)
    frame = pl.read_parquet(cache_dir / "part-*.parquet")
    assert frame.height == len(cache)
    mean = frame.select(pl.col("instance_class").list.len().mean()).item()
    samples = {s.sample_id: s for s in cache}
    assert mean == pytest.approx(np.mean([s.num_instances for s in samples.values()]))
    row = frame.filter(pl.col("sample_id") == "s-017").row(0, named=True)
    sample = samples["s-017"]
    points = np.array(row["instance_points"], dtype=np.float32)
    assert np.array_equal(points.reshape(sample.instance_points.shape), sample.instance_points)
    mask = np.unpackbits(np.frombuffer(row["mask"], np.uint8), count=sample.mask.size)
    assert np.array_equal(mask.reshape(sample.mask.shape), sample.mask)


def test_pandas_and_schema_metadata(cache_dir: Path) -> None:
    frame = pq.read_table(cache_dir / "part-00000.parquet").to_pandas()
    assert list(frame.columns)[:6] == [
        "sample_id",
        "dataset",
        "split",
        "scene_id",
        "location",
        "timestamp_ns",
    ]
    metadata = pq.read_schema(cache_dir / "part-00000.parquet").metadata
    assert metadata[b"mapdata.format_version"] == str(FORMAT_VERSION).encode()
