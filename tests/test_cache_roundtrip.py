"""Cache round trips: every column comes back bit-exactly; lookups, projection, interval."""

from __future__ import annotations

import hashlib
import itertools
import pickle
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapdata.cache.reader import MapCache
from mapdata.cache.schema import samples_to_table, table_to_samples
from mapdata.cache.shards import write_shard
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import CameraRecord, GTConfig, MapSample

CONFIG = GTConfig(roi=(-3.0, -1.5, 3.0, 1.5), num_points=4, resolution=0.3)

_CACHE_NUMBERS = itertools.count()
# Instance coordinates: every finite float32 (the writer and reader refuse NaN and inf,
# tests/test_cache_finite.py).
float32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
float64s = st.floats(allow_nan=False)
texts = st.text(max_size=8)


def _float32_array(draw: st.DrawFn, shape: tuple[int, ...]) -> np.ndarray:
    size = int(np.prod(shape))
    values = draw(st.lists(float32s, min_size=size, max_size=size))
    return np.array(values, dtype=np.float32).reshape(shape)


@st.composite
def cameras(draw: st.DrawFn, with_pose: bool = False, with_token: bool = False) -> CameraRecord:
    pose = np.array(draw(st.lists(float64s, min_size=16, max_size=16))).reshape(4, 4)
    return CameraRecord(
        name=draw(texts),
        path=draw(texts),
        timestamp_ns=draw(st.integers(-(2**63), 2**63 - 1)),
        width=draw(st.integers(0, 2**31 - 1)),
        height=draw(st.integers(0, 2**31 - 1)),
        intrinsics=np.array(draw(st.lists(float64s, min_size=9, max_size=9))).reshape(3, 3),
        cam2ego=np.array(draw(st.lists(float64s, min_size=16, max_size=16))).reshape(4, 4),
        ego2global=pose if with_pose else None,
        token=draw(texts) if with_token else None,
    )


@st.composite
def map_samples(draw: st.DrawFn, sample_id: str) -> MapSample:
    n = draw(st.integers(0, 4))
    vertex_counts = draw(st.lists(st.integers(0, 5), min_size=n, max_size=n))
    has_mask = draw(st.booleans())
    shape = CONFIG.raster_shape
    mask = None
    if has_mask:
        bits = draw(st.binary(min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
        mask = (np.frombuffer(bits, np.uint8) & 1).reshape(shape)
    return MapSample(
        sample_id=sample_id,
        dataset=draw(texts),
        split=draw(texts),
        scene_id=draw(st.sampled_from(["a", "b", "ü-scene"])),
        location=draw(texts),
        timestamp_ns=draw(st.integers(-(2**63), 2**63 - 1)),
        ego2global=np.array(draw(st.lists(float64s, min_size=16, max_size=16))).reshape(4, 4),
        lidar2ego=np.array(draw(st.lists(float64s, min_size=16, max_size=16))).reshape(4, 4),
        cameras=draw(st.lists(cameras(draw(st.booleans()), draw(st.booleans())), max_size=2)),
        instance_class=np.array(draw(st.lists(st.integers(-128, 127), min_size=n, max_size=n)))
        .astype(np.int8)
        .reshape(n),
        instance_closed=np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool),
        instance_polyline=[_float32_array(draw, (k, 3)) for k in vertex_counts],
        instance_points=_float32_array(draw, (n, CONFIG.num_points, 3)),
        mask=mask,
        lidar_path=draw(st.none() | texts),
        prev_sample_id=draw(st.none() | texts),
        next_sample_id=draw(st.none() | texts),
    )


@st.composite
def sample_batches(draw: st.DrawFn) -> list[MapSample]:
    count = draw(st.integers(1, 6))
    return [draw(map_samples(f"id-{i}")) for i in range(count)]


def bits(array: np.ndarray) -> bytes:
    """Raw bytes: equal iff bit-identical (so -0.0 != 0.0, and shapes/dtypes must match)."""
    array = np.ascontiguousarray(array)
    return f"{array.dtype}{array.shape}".encode() + array.tobytes()


def assert_same_sample(a: MapSample, b: MapSample) -> None:
    for name in ("sample_id", "dataset", "split", "scene_id", "location", "timestamp_ns"):
        assert getattr(a, name) == getattr(b, name), name
    for name in ("lidar_path", "prev_sample_id", "next_sample_id"):  # format 2
        assert getattr(a, name) == getattr(b, name), name
    for name in ("ego2global", "lidar2ego", "instance_class", "instance_closed"):
        assert bits(getattr(a, name)) == bits(getattr(b, name)), name
    assert bits(a.instance_points) == bits(b.instance_points)
    assert [bits(x) for x in a.instance_polyline] == [bits(x) for x in b.instance_polyline]
    assert (a.mask is None) == (b.mask is None)
    if a.mask is not None:
        assert bits(a.mask) == bits(b.mask)
    assert len(a.cameras) == len(b.cameras)
    for ca, cb in zip(a.cameras, b.cameras, strict=True):
        assert (ca.name, ca.path, ca.timestamp_ns, ca.width, ca.height) == (
            cb.name,
            cb.path,
            cb.timestamp_ns,
            cb.width,
            cb.height,
        )
        assert bits(np.asarray(ca.intrinsics)) == bits(cb.intrinsics)
        assert bits(np.asarray(ca.cam2ego)) == bits(cb.cam2ego)
        assert ca.token == cb.token
        assert (ca.ego2global is None) == (cb.ego2global is None)
        if ca.ego2global is not None:
            assert bits(np.asarray(ca.ego2global)) == bits(cb.ego2global)


@settings(max_examples=60, deadline=None)
@given(sample_batches())
def test_table_round_trip_is_bit_exact(samples: list[MapSample]) -> None:
    table = samples_to_table(samples, CONFIG)
    back = table_to_samples(table, CONFIG, with_mask=True)
    for a, b in zip(samples, back, strict=True):
        assert_same_sample(a, b)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(samples=sample_batches())
def test_shard_round_trip_is_bit_exact(tmp_path: Path, samples: list[MapSample]) -> None:
    out = tmp_path / f"cache-{next(_CACHE_NUMBERS)}"
    with CacheWriter(out, CONFIG, "d", "s", shard_size=4, row_group_size=2) as writer:
        for sample in samples:
            sample.dataset, sample.split = "d", "s"
            writer.add(sample)
    cache = MapCache(out, with_mask=True)
    assert len(cache) == len(samples)
    expected = sorted(samples, key=lambda s: (s.scene_id, s.timestamp_ns, s.sample_id))
    # Within a shard rows are sorted; shards follow one another in write order.
    by_id = {s.sample_id: s for s in samples}
    for index, sample_id in enumerate(cache.sample_ids):
        assert_same_sample(by_id[sample_id], cache[index])
        assert_same_sample(by_id[sample_id], cache.get(sample_id))
    for got, want in zip(cache, [by_id[i] for i in cache.sample_ids], strict=True):
        assert_same_sample(want, got)
    if len(samples) <= 4:
        assert cache.sample_ids == [s.sample_id for s in expected]


def test_rows_are_sorted_within_a_shard_when_fed_out_of_order(tmp_path: Path) -> None:
    samples = synthetic_samples(6, GTConfig(), samples_per_scene=3, counts=(1, 1, 1))
    with CacheWriter(tmp_path / "c", GTConfig(), "synthetic", "val", shard_size=10) as writer:
        for sample in reversed(samples):
            writer.add(sample)
    cache = MapCache(tmp_path / "c")
    assert cache.sample_ids == [s.sample_id for s in samples]
    assert cache.scene_ids == ["scene-00000"] * 3 + ["scene-00001"] * 3


def test_same_input_gives_identical_shard_bytes(tmp_path: Path) -> None:
    samples = synthetic_samples(5, GTConfig(), counts=(2, 1, 1))
    digests = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        info = write_shard(tmp_path / name / "part-00000.parquet", samples, GTConfig())
        data = (tmp_path / name / "part-00000.parquet").read_bytes()
        assert info.sha256 == hashlib.sha256(data).hexdigest()
        digests.append(info.sha256)
    assert digests[0] == digests[1]


def test_write_shard_never_replaces_an_existing_file(tmp_path: Path) -> None:
    samples = synthetic_samples(2, GTConfig(), counts=(1, 0, 0))
    path = tmp_path / "part-00003.parquet"
    write_shard(path, samples, GTConfig())
    before = path.read_bytes()
    with pytest.raises(InputError, match=r"part-00003\.parquet.*already exists"):
        write_shard(path, samples[:1], GTConfig())
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part-00003.parquet"]


@pytest.fixture
def small_cache(tmp_path: Path) -> tuple[Path, list[MapSample]]:
    """Two scenes of 6 and 5 frames, split over shards of 4 rows and row groups of 3."""
    config = GTConfig()
    samples = synthetic_samples(6, config, samples_per_scene=6, counts=(2, 1, 1))
    samples += synthetic_samples(5, config, samples_per_scene=5, seed=1, counts=(1, 0, 2))
    for sample in samples[6:]:
        sample.scene_id = "scene-zzz"
        sample.sample_id = f"scene-zzz/{sample.timestamp_ns}"
    with CacheWriter(
        tmp_path / "c", config, "synthetic", "val", shard_size=4, row_group_size=3
    ) as writer:
        for sample in samples:
            writer.add(sample)
    return tmp_path / "c", samples


def test_index_lookup_and_negative_indices(small_cache: tuple[Path, list[MapSample]]) -> None:
    path, samples = small_cache
    cache = MapCache(path, with_mask=True)
    assert len(cache) == 11
    assert cache.sample_ids == [s.sample_id for s in samples]
    assert_same_sample(samples[-1], cache[-1])
    assert_same_sample(samples[5], cache.get(samples[5].sample_id))
    assert cache.index_of(samples[7].sample_id) == 7
    with pytest.raises(IndexError):
        cache[11]
    with pytest.raises(KeyError, match="nope"):
        cache.get("nope")


def test_interval_keeps_every_kth_frame_of_each_scene(
    small_cache: tuple[Path, list[MapSample]],
) -> None:
    path, samples = small_cache
    cache = MapCache(path, interval=4, interval_scope="scene")
    # scene 0 has frames 0..5 -> 0, 4; scene zzz has frames 6..10 -> 6, 10.
    assert cache.sample_ids == [samples[i].sample_id for i in (0, 4, 6, 10)]
    assert [s.sample_id for s in cache] == cache.sample_ids
    assert cache[3].sample_id == samples[10].sample_id
    assert cache.read_columns(["sample_id"]).column(0).to_pylist() == cache.sample_ids
    assert samples[1].sample_id not in cache


def test_projection_and_mask_only_when_asked(small_cache: tuple[Path, list[MapSample]]) -> None:
    path, samples = small_cache
    plain = MapCache(path)
    assert plain[0].mask is None
    projected = MapCache(path, columns=["instance_class"])
    sample = projected[2]
    assert bits(sample.instance_class) == bits(samples[2].instance_class)
    assert sample.instance_polyline == [] and sample.cameras == []
    assert sample.timestamp_ns == samples[2].timestamp_ns  # index columns always present
    assert np.isnan(sample.ego2global).all()
    with pytest.raises(ValueError, match="unknown column"):
        MapCache(path, columns=["instance_colour"])


def test_read_columns_matches_samples(small_cache: tuple[Path, list[MapSample]]) -> None:
    path, samples = small_cache
    table = MapCache(path).read_columns(["sample_id", "instance_class", "instance_polyline"])
    assert isinstance(table, pa.Table) and table.num_rows == 11
    assert table.column("sample_id").to_pylist() == [s.sample_id for s in samples]
    counts = [len(v) for v in table.column("instance_class").to_pylist()]
    assert counts == [s.num_instances for s in samples]


def test_cache_pickles_without_file_handles(small_cache: tuple[Path, list[MapSample]]) -> None:
    path, _ = small_cache
    cache = MapCache(path)
    cache[0]
    clone = pickle.loads(pickle.dumps(cache))
    assert clone._files == {}
    assert_same_sample(cache[9], clone[9])
