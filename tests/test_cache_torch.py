"""MapDataset and collate_samples: keys, shapes, padding, normalization, workers, sharding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader
from torch.utils.data.distributed import DistributedSampler

from mapdata.cache.torch import MapDataset, collate_samples
from mapdata.cache.writer import CacheWriter
from mapdata.permute import permute
from mapdata.raster import rasterize
from mapdata.resample import normalize
from mapdata.sample import make_sample
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import ALL_CLASS_NAMES, PAD_VALUE, GTConfig, MapClass, MapInstance, MapSample

CONFIG = GTConfig()
KEYS = {"sample_id", "classes", "instance_valid", "points", "orderings", "ordering_valid", "mask"}


def _sample(index: int, instances: list[MapInstance]) -> MapSample:
    return make_sample(
        sample_id=f"s{index:03d}",
        dataset="synthetic",
        split="val",
        scene_id=f"scene-{index // 5}",
        location="here",
        timestamp_ns=index * 100,
        ego2global=np.eye(4),
        lidar2ego=None,
        cameras=[],
        instances=instances,
        config=CONFIG,
    )


LINE = MapInstance(MapClass.DIVIDER, np.array([[0.0, 0.0], [10.0, 0.0]]))
SQUARE = MapInstance(
    MapClass.PED_CROSSING,
    np.array([[0.0, 0.0], [0.0, 4.0], [4.0, 4.0], [4.0, 0.0], [0.0, 0.0]]),
    closed=True,
)


def test_collate_hand_example() -> None:
    batch = collate_samples([_sample(0, [LINE, SQUARE]), _sample(1, [])], CONFIG)
    assert set(batch) == KEYS
    assert batch["sample_id"] == ["s000", "s001"]
    assert batch["classes"].tolist() == [[0, 1], [-1, -1]]
    assert batch["instance_valid"].tolist() == [[True, True], [False, False]]
    assert batch["points"].shape == (2, 2, 20, 2) and batch["points"].dtype == torch.float32
    assert batch["orderings"].shape == (2, 2, 19, 20, 2)
    assert batch["ordering_valid"].sum(dim=2).tolist() == [[2, 4], [0, 0]]
    # (0, 0) is the ROI centre; (10, 0) is x = (10 + 30) / 60 of the way forward.
    assert batch["points"][0, 0, 0].tolist() == [0.5, 0.5]
    assert batch["points"][0, 0, -1].tolist() == pytest.approx([40 / 60, 0.5])
    assert torch.equal(batch["orderings"][0, 0, 1], batch["points"][0, 0].flip(0))
    assert (batch["orderings"][0, 0, 2:] == PAD_VALUE).all()
    assert (batch["orderings"][1] == PAD_VALUE).all() and (batch["points"][1] == 0).all()
    assert batch["mask"].shape == (2, 3, 200, 100) and batch["mask"].dtype == torch.uint8
    assert set(batch["mask"].unique().tolist()) == {0, 1}


def test_empty_batch_has_one_padded_instance() -> None:
    batch = collate_samples([_sample(0, [])], CONFIG, normalize=False, dims=3, ordering="full")
    assert batch["classes"].shape == (1, 1)
    assert batch["points"].shape == (1, 1, 20, 3)
    assert batch["orderings"].shape == (1, 1, 38, 20, 3)
    assert not batch["ordering_valid"].any()


def test_orderings_are_permute_of_the_cached_polylines() -> None:
    rng = np.random.default_rng(0)
    samples = []
    for index in range(4):
        instances = [
            MapInstance(MapClass.BOUNDARY, np.cumsum(rng.normal(0, 3, (7, 3)), axis=0)),
            SQUARE,
        ]
        samples.append(_sample(index, instances))
    for normalized in (True, False):
        batch = collate_samples(samples, CONFIG, normalize=normalized, dims=3)
        for b, sample in enumerate(samples):
            want, valid = permute(
                sample.instance_polyline, sample.instance_closed, 20, "maptr_v2", CONFIG.roi
            )
            if normalized:
                want = np.where(valid[..., None, None], normalize(want, CONFIG.roi), PAD_VALUE)
            got = batch["orderings"][b, : sample.num_instances].numpy()
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
            assert np.array_equal(batch["ordering_valid"][b, :2].numpy(), valid)
            # The identity ordering is the cached fixed-number points.
            np.testing.assert_array_equal(got[:, 0], batch["points"][b, :2].numpy())
            points = sample.instance_points
            want_points = normalize(points, CONFIG.roi) if normalized else points
            np.testing.assert_array_equal(batch["points"][b, :2].numpy(), want_points)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("torch") / "cache"
    with CacheWriter(out, CONFIG, "synthetic", "val", shard_size=7, row_group_size=3) as writer:
        for index in range(20):
            writer.add(_sample(index, [LINE, SQUARE][: index % 3]))
    return out


def test_dataset_reads_what_collate_needs(cache_dir: Path) -> None:
    dataset = MapDataset(cache_dir, interval=5)
    assert len(dataset) == 4  # 4 scenes of 5 frames, first of each
    batch = dataset.collate([dataset[i] for i in range(len(dataset))])
    assert batch["sample_id"] == ["s000", "s005", "s010", "s015"]
    assert "mask" in batch
    no_mask = MapDataset(cache_dir, with_mask=False)
    assert "mask" not in no_mask.collate([no_mask[0], no_mask[1]])


def test_workers_and_distributed_sampler_see_every_sample_once(cache_dir: Path) -> None:
    dataset = MapDataset(cache_dir)
    seen: list[str] = []
    for rank in range(2):
        sampler = DistributedSampler(dataset, num_replicas=2, rank=rank, shuffle=True, seed=1)
        loader = DataLoader(
            dataset, batch_size=3, sampler=sampler, num_workers=2, collate_fn=dataset.collate
        )
        for batch in loader:
            seen.extend(batch["sample_id"])
            assert batch["orderings"].shape[2:] == (19, 20, 2)
    assert sorted(seen) == sorted(f"s{i:03d}" for i in range(20))


def test_four_class_cache_collates_centerlines_as_open_lines(tmp_path: Path) -> None:
    """A four-class cache: class 3 in "classes", a fourth mask channel, and centerlines
    ordered as dividers (forward, reversed) in both ordering modes."""
    config = GTConfig(classes=ALL_CLASS_NAMES)
    samples = synthetic_samples(5, config, seed=2, counts=(1, 1, 1, 2), vertices=8)
    with CacheWriter(tmp_path / "four", config, "synthetic", "val", shard_size=2) as writer:
        for sample in samples:
            writer.add(sample)
    for ordering in ("maptr_v2", "full"):
        dataset = MapDataset(tmp_path / "four", ordering=ordering)
        batch = dataset.collate(dataset.__getitems__(range(len(dataset))))
        assert batch["mask"].shape == (5, 4, 200, 100)
        lanes = batch["classes"] == MapClass.CENTERLINE
        assert lanes.sum(dim=1).tolist() == [2] * 5
        assert (batch["ordering_valid"][lanes].sum(dim=1) == 2).all()
        orderings = batch["orderings"][lanes]
        assert torch.equal(orderings[:, 1], orderings[:, 0].flip(1))
        assert torch.equal(orderings[:, 0], batch["points"][lanes])
    for b, sample in enumerate(samples):
        want = rasterize(
            sample.instance_class, sample.instance_polyline, sample.instance_closed, config
        )
        assert torch.equal(batch["mask"][b], torch.from_numpy(want)) and want[3].any()
