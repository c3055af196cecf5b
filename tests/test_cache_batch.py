"""The flat batch path: MapCache.read_batch, SampleBatch, collate_batch, MapDataset.__getitems__.

Every result is checked against the per-sample path (MapCache[i] + collate_samples), which the
round-trip tests pin to the written samples.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.utils.data import DataLoader

from mapdata.cache.batch import SampleBatch, table_to_batch
from mapdata.cache.reader import MapCache
from mapdata.cache.schema import samples_to_table
from mapdata.cache.torch import MapDataset, collate_batch, collate_samples
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.mapgr.train import batch_to_device
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig

CONFIG = GTConfig()
NUM_SAMPLES = 23


@pytest.fixture(scope="module")
def samples() -> list:
    return synthetic_samples(NUM_SAMPLES, CONFIG, seed=3, samples_per_scene=6)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory, samples: list) -> Path:
    out = tmp_path_factory.mktemp("batch") / "cache"
    with CacheWriter(out, CONFIG, "synthetic", "val", shard_size=8, row_group_size=3) as writer:
        for sample in samples:
            writer.add(sample)
    return out


def assert_batches_equal(got: SampleBatch, want: SampleBatch) -> None:
    for field in fields(SampleBatch):
        a, b = getattr(got, field.name), getattr(want, field.name)
        if isinstance(b, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), field.name
        else:
            assert a == b, field.name


def assert_collated_equal(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key, value in want.items():
        if isinstance(value, torch.Tensor):
            assert got[key].dtype == value.dtype and torch.equal(got[key], value), key
        else:
            assert got[key] == value, key


@settings(max_examples=40, deadline=None)
@given(indices=st.lists(st.integers(-NUM_SAMPLES, NUM_SAMPLES - 1), max_size=12))
def test_read_batch_is_the_samples_in_the_requested_order(cache_dir: Path, indices: list) -> None:
    # Any order, across shards and row groups, repeats and negative indices included.
    cache = MapCache(cache_dir, with_mask=True)
    want = SampleBatch.from_samples([cache[i] for i in indices], CONFIG)
    assert_batches_equal(cache.read_batch(indices), want)


def test_read_batch_of_whole_row_groups_and_without_masks(cache_dir: Path) -> None:
    cache = MapCache(cache_dir)
    batch = cache.read_batch(range(6))  # row groups of 3: read whole, no row selection
    assert batch.masks is None and len(batch) == 6
    assert_batches_equal(batch, SampleBatch.from_samples([cache[i] for i in range(6)], CONFIG))
    empty = cache.read_batch([])
    assert len(empty) == 0 and empty.points.shape == (0, CONFIG.num_points, 3)


def test_read_batch_rejects_out_of_range(cache_dir: Path) -> None:
    with pytest.raises(IndexError, match="out of range"):
        MapCache(cache_dir).read_batch([0, NUM_SAMPLES])


def test_interval_applies_to_read_batch(cache_dir: Path) -> None:
    cache = MapCache(cache_dir, interval=4)
    batch = cache.read_batch(range(len(cache)))
    assert batch.sample_ids == cache.sample_ids


@pytest.mark.parametrize(
    ("mode", "dims", "normalize"),
    [("maptr_v2", 2, True), ("maptr_v2", 3, False), ("full", 2, True), ("full", 3, True)],
)
def test_collate_batch_equals_collate_samples(
    cache_dir: Path, mode: str, dims: int, normalize: bool
) -> None:
    cache = MapCache(cache_dir, with_mask=True)
    indices = [5, 0, 17, 9, 9, 22]
    options = {"normalize": normalize, "dims": dims, "ordering": mode}
    got = collate_batch(cache.read_batch(indices), CONFIG, **options)
    want = collate_samples([cache[i] for i in indices], CONFIG, **options)
    assert_collated_equal(got, want)
    assert got["mask"].dtype == torch.uint8


def test_dataloader_uses_getitems_and_matches_the_per_sample_path(cache_dir: Path) -> None:
    dataset = MapDataset(cache_dir)
    calls = []
    original = dataset.cache.read_batch

    def spy(indices: list) -> SampleBatch:
        calls.append(list(indices))
        return original(indices)

    dataset.cache.read_batch = spy  # type: ignore[method-assign]
    sampler = torch.utils.data.RandomSampler(dataset, generator=torch.Generator().manual_seed(0))
    loader = DataLoader(dataset, batch_size=5, sampler=sampler, collate_fn=dataset.collate)
    seen = []
    for batch, indices in zip(loader, calls, strict=False):
        want = dataset.collate([dataset[i] for i in indices])
        assert_collated_equal(batch, want)
        seen.extend(batch["sample_id"])
    assert len(calls) == 5 and sorted(seen) == sorted(dataset.cache.sample_ids)


def test_batch_to_device_turns_the_uint8_mask_into_float(cache_dir: Path) -> None:
    dataset = MapDataset(cache_dir)
    batch = dataset.collate(dataset.__getitems__([0, 1]))
    moved = batch_to_device(batch, torch.device("cpu"))
    assert moved["mask"].dtype == torch.float32
    assert torch.equal(moved["mask"], batch["mask"].float())


def test_mixed_and_malformed_masks_are_errors(samples: list) -> None:
    table = samples_to_table(samples[:3], CONFIG)
    ids = [s.sample_id for s in samples[:3]]
    masks = table.column("mask").to_pylist()
    short = table.set_column(
        table.schema.get_field_index("mask"),
        "mask",
        pa.array([masks[0], masks[1][:-1], masks[2]], pa.binary()),
    )
    with pytest.raises(InputError, match="mask holds 7499 bytes, 7500 expected") as error:
        table_to_batch(short, ids, CONFIG, with_mask=True, where="shard.parquet")
    assert error.value.record == samples[1].sample_id and "shard.parquet" in str(error.value)
    holes = table.set_column(
        table.schema.get_field_index("mask"), "mask", pa.array([masks[0], None, masks[2]])
    )
    with pytest.raises(InputError, match="no mask while others"):
        table_to_batch(holes, ids, CONFIG, with_mask=True, where="shard.parquet")
    no_mask = replace(samples[1], mask=None)
    with pytest.raises(ValueError, match="no mask while others"):
        SampleBatch.from_samples([samples[0], no_mask], CONFIG)
