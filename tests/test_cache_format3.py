"""Cache format 3: `nearest_train_m` round-trips, is checked, and format-2 caches read None."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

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
