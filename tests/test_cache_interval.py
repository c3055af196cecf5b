"""`MapCache(interval=, interval_scope=)`: the baseline's global selection by default, every
k-th frame per scene on request (issue 14, item 9); `MapDataset` passes both through."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cache.reader import MapCache, select_rows
from mapdata.cache.synthetic import synthetic_samples
from mapdata.cache.torch import MapDataset
from mapdata.cache.writer import CacheWriter
from mapdata.types import GTConfig


def reference_split_selection(frames: list[tuple[str, int, str]], k: int) -> list[int]:
    """MapTRv2 (hustvl/MapTR maptrv2, AV2 load_annotations): sorted(frames, by timestamp)
    [::k]; ties broken by scene then sample id. Returns row numbers, ascending."""
    order = sorted(range(len(frames)), key=lambda i: (frames[i][1], frames[i][0], frames[i][2]))
    return sorted(order[::k])


def reference_scene_selection(frames: list[tuple[str, int, str]], k: int) -> list[int]:
    """Every k-th frame of each scene by timestamp."""
    kept = []
    for scene in sorted({f[0] for f in frames}):
        rows = sorted(
            (i for i, f in enumerate(frames) if f[0] == scene), key=lambda i: frames[i][1]
        )
        kept += rows[::k]
    return sorted(kept)


frame_lists = st.lists(
    st.tuples(st.sampled_from(["a", "b", "c"]), st.integers(0, 50)), min_size=0, max_size=40
).map(lambda rows: [(scene, stamp, f"{scene}/{i}") for i, (scene, stamp) in enumerate(rows)])


@settings(max_examples=300, deadline=None)
@given(frames=frame_lists, k=st.integers(1, 6))
def test_selection_matches_the_literal_rules(frames: list[tuple[str, int, str]], k: int) -> None:
    scenes = np.array([f[0] for f in frames], dtype=object)
    stamps = np.array([f[1] for f in frames], dtype=np.int64)
    ids = [f[2] for f in frames]
    split = select_rows(scenes, stamps, ids, k, "split")
    assert split.tolist() == reference_split_selection(frames, k)
    scene = select_rows(scenes, stamps, ids, k, "scene")
    assert scene.tolist() == reference_scene_selection(frames, k)


@pytest.fixture
def cache_dir(tmp_path: Path) -> Path:
    """Two scenes of 6 and 5 frames (frame counts that are not multiples of 4)."""
    config = GTConfig()
    samples = synthetic_samples(11, config, samples_per_scene=6, counts=(1, 0, 0))
    with CacheWriter(tmp_path / "c", config, "synthetic", "val", shard_size=4) as writer:
        for sample in samples:
            writer.add(sample)
    return tmp_path / "c"


def test_default_scope_is_split_and_mapdataset_passes_it_through(cache_dir: Path) -> None:
    every = MapCache(cache_dir)
    frames = list(zip(every.scene_ids, every.timestamps_ns.tolist(), every.sample_ids, strict=True))
    split_ids = [every.sample_ids[i] for i in reference_split_selection(frames, 4)]
    scene_ids = [every.sample_ids[i] for i in reference_scene_selection(frames, 4)]
    assert split_ids != scene_ids  # 6 + 5 frames: the two protocols differ
    assert MapCache(cache_dir, interval=4).sample_ids == split_ids
    assert MapCache(cache_dir, interval=4, interval_scope="scene").sample_ids == scene_ids
    assert MapCache(cache_dir, interval=4).all_sample_ids == every.sample_ids
    dataset = MapDataset(cache_dir, interval=4)
    assert dataset.cache.sample_ids == split_ids
    assert MapDataset(cache_dir, interval=4, interval_scope="scene").cache.sample_ids == scene_ids
    with pytest.raises(ValueError, match="interval_scope"):
        MapCache(cache_dir, interval=4, interval_scope="log")
