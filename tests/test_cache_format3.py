"""Cache format 3: `nearest_train_m` and `instance_track_id` round-trip, are checked, and caches
without them read None."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.schema import check_sample
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig

CONFIG = GTConfig(roi=(-20.0, -10.0, 20.0, 10.0), num_points=5, resolution=1.0)


def test_nearest_train_m_round_trips_with_nulls_and_inf(tmp_path: Path) -> None:
    values = [3.25, None, math.inf, 0.0]
    samples = [
        replace(s, nearest_train_m=v)
        for s, v in zip(synthetic_samples(4, CONFIG), values, strict=True)
    ]
    with CacheWriter(tmp_path / "c", CONFIG, "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    cache = MapCache(tmp_path / "c")
    assert [cache.get(s.sample_id).nearest_train_m for s in samples] == values
    shard = next((tmp_path / "c").glob("part-*.parquet"))
    assert pq.read_schema(shard).field("nearest_train_m").type == "double"


@pytest.mark.parametrize("bad", [math.nan, -1.0, "3"])
def test_a_bad_nearest_train_m_is_refused(bad: object) -> None:
    sample = replace(synthetic_samples(1, CONFIG)[0], nearest_train_m=bad)
    with pytest.raises(InputError, match="nearest_train_m"):
        check_sample(sample, CONFIG, "here")


def test_instance_track_ids_round_trip_with_nulls(tmp_path: Path) -> None:
    base = synthetic_samples(3, CONFIG)
    ids = [np.arange(s.num_instances, dtype=np.int64) * 7 + 3 for s in base[:2]] + [None]
    samples = [replace(s, instance_track_id=v) for s, v in zip(base, ids, strict=True)]
    with CacheWriter(tmp_path / "c", CONFIG, "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    cache = MapCache(tmp_path / "c")
    for sample, want in zip(samples, ids, strict=True):
        got = cache.get(sample.sample_id).instance_track_id
        if want is None:
            assert got is None
        else:
            assert got.dtype == np.int64
            np.testing.assert_array_equal(got, want)
    shard = next((tmp_path / "c").glob("part-*.parquet"))
    assert pq.read_schema(shard).field("instance_track_id").type.value_type == "int64"


def test_a_cache_without_the_track_id_column_reads_none(tmp_path: Path) -> None:
    samples = [
        replace(s, instance_track_id=np.arange(s.num_instances, dtype=np.int64))
        for s in synthetic_samples(2, CONFIG)
    ]
    with CacheWriter(tmp_path / "c", CONFIG, "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    shard = next((tmp_path / "c").glob("part-*.parquet"))
    table = pq.read_table(shard)
    pq.write_table(table.drop_columns(["instance_track_id"]), shard)
    cache = MapCache(tmp_path / "c")
    assert all(sample.instance_track_id is None for sample in cache)


@pytest.mark.parametrize(
    ("ids", "problem"),
    [
        ("short", "int64"),
        ("dtype", "int64"),
        ("repeat", "repeats an id"),
    ],
)
def test_bad_track_ids_are_refused(ids: object, problem: str) -> None:
    sample = synthetic_samples(1, CONFIG)[0]
    n = sample.num_instances
    assert n >= 2
    if ids == "short":
        ids = np.zeros(n - 1, np.int64)
    elif ids == "dtype":
        ids = np.arange(n, dtype=np.int32)
    elif ids == "repeat":
        ids = np.zeros(n, np.int64)
    with pytest.raises(InputError, match=problem):
        check_sample(replace(sample, instance_track_id=ids), CONFIG, "here")
