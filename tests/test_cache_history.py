"""MapDataset(history=k): earlier frames' GT moved into the current GT frame."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cache.history import TRACK_COLUMN, HistoryReader, previous_positions
from mapdata.cache.reader import MapCache
from mapdata.cache.schema import COLUMN_NAMES
from mapdata.cache.torch import MapDataset
from mapdata.cache.writer import CacheWriter
from mapdata.converters.av2 import Av2Converter
from mapdata.geometry import Frame
from mapdata.gt_frame import current_from_previous, gt_from_global, move_points
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample

CONFIG = GTConfig()
angle = st.floats(-math.pi, math.pi)
small_angle = st.floats(-0.1, 0.1)
offset = st.floats(-3000.0, 3000.0)


def rotation(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    cz, sz, cy, sy, cx, sx = (f(a) for a in (yaw, pitch, roll) for f in (math.cos, math.sin))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    """A global_from_ego with a small pitch and roll, as real ego poses have."""
    pose = np.eye(4)
    pose[:3, :3] = rotation(draw(angle), draw(small_angle), draw(small_angle))
    pose[:3, 3] = [draw(offset), draw(offset), draw(st.floats(-50, 50))]
    return pose


@st.composite
def lidar_mounts(draw: st.DrawFn) -> np.ndarray:
    """An ego_from_lidar: nuScenes' LIDAR_TOP is yawed about -90 degrees, a little off."""
    mount = np.eye(4)
    mount[:3, :3] = rotation(-math.pi / 2 + draw(small_angle), draw(small_angle), 0.0)
    mount[:3, 3] = [draw(st.floats(-1, 1)), draw(st.floats(-1, 1)), draw(st.floats(1, 2))]
    return mount


GT_FRAMES = [("se3", "ego"), ("yaw", "ego"), ("yaw", "lidar")]


@settings(max_examples=200, deadline=None)
@given(
    which=st.sampled_from(GT_FRAMES),
    first=poses(),
    second=poses(),
    mount=lidar_mounts(),
    seed=st.integers(0, 2**16),
)
def test_moving_to_the_next_frame_and_back_is_identity(
    which: tuple[str, str], first: np.ndarray, second: np.ndarray, mount: np.ndarray, seed: int
) -> None:
    gt_pose, origin = which
    previous = gt_from_global(first, mount, gt_pose=gt_pose, origin=origin)
    current = gt_from_global(second, mount, gt_pose=gt_pose, origin=origin)
    points = np.random.default_rng(seed).uniform(-60, 60, (40, 3))
    forward = current_from_previous(current, previous)
    back = current_from_previous(previous, current)
    moved = move_points(points, forward)
    assert np.abs(move_points(moved, back) - points).max() < 1e-9
    # The same point of the world, seen from both frames.
    world = move_points(points, np.linalg.inv(previous))
    assert np.abs(move_points(world, current) - moved).max() < 1e-9


@settings(max_examples=100, deadline=None)
@given(pose=poses(), mount=lidar_mounts(), origin=st.sampled_from(["ego", "lidar"]))
def test_yaw_only_gt_frame_is_the_converters_frame(
    pose: np.ndarray, mount: np.ndarray, origin: str
) -> None:
    """nuScenes draws its 2D map in `Frame.from_pose` (docs/core.md): the same xy, z kept."""
    world = np.random.default_rng(0).uniform(-3000, 3000, (30, 3))
    moved = move_points(world, gt_from_global(pose, mount, gt_pose="yaw", origin=origin))
    frame = Frame.from_pose(pose, origin, mount)
    assert np.abs(moved[:, :2] - frame.to_frame_xy(world)).max() < 1e-9
    assert np.array_equal(moved[:, 2], world[:, 2])


def test_av2_gt_frame_is_the_full_ego_inverse() -> None:
    pose = np.eye(4)
    pose[:3, :3] = rotation(0.7, 0.05, -0.03)
    pose[:3, 3] = [100.0, -40.0, 12.0]
    world = move_points(np.array([[1.0, 2.0, 3.0]]), pose)
    ego = move_points(world, gt_from_global(pose, np.eye(4), gt_pose="se3", origin="ego"))
    assert np.abs(ego - [[1.0, 2.0, 3.0]]).max() < 1e-12
    with pytest.raises(ValueError, match="ego frame"):
        gt_from_global(pose, np.eye(4), gt_pose="se3", origin="lidar")


def test_previous_positions_by_scene_and_time() -> None:
    scenes = ["b", "a", "a", "b", "a"]
    stamps = np.array([5, 3, 1, 2, 2])
    previous = previous_positions(scenes, stamps, 2)
    # Scene a by time: 2, 4, 1; scene b: 3, 0.
    assert previous.tolist() == [[3, -1], [4, 2], [-1, -1], [-1, -1], [2, -1]]


def write_cache(out: Path, samples: list[MapSample], dataset: str = "av2") -> Path:
    with CacheWriter(out, CONFIG, dataset, "val", shard_size=5, row_group_size=2) as writer:
        for sample in samples:
            writer.add(sample)
    return out


@pytest.fixture(scope="module")
def av2_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic AV2 log converted at 10 Hz (poses with pitch and roll): consecutive frames
    see the same map elements."""
    root = tmp_path_factory.mktemp("av2")
    split = root / "av2" / "val"
    write_av2_log(split, SyntheticAv2Log("log-history", seed=3, num_sweeps=8))
    converter = Av2Converter(split.parent, split.name, CONFIG, frames="sensor")
    (task,) = converter.list_tasks().tasks
    samples = [s for s in converter.convert_task(task, frozenset()) if isinstance(s, MapSample)]
    assert len(samples) >= 5
    return write_cache(root / "cache", samples)


def batch_of(dataset: MapDataset, indices: list[int]) -> dict:
    return dataset.collate(dataset.__getitems__(indices))


def distance_to_line(point: np.ndarray, line: np.ndarray) -> float:
    """3D distance from a point to a polyline [K, 3]."""
    start, end = line[:-1], line[1:]
    along = end - start
    length2 = np.maximum((along**2).sum(axis=1), 1e-18)
    t = np.clip(((point - start) * along).sum(axis=1) / length2, 0.0, 1.0)
    return float(np.sqrt((((start + t[:, None] * along) - point) ** 2).sum(axis=1)).min())


def test_static_elements_land_on_the_current_frames_lines(av2_cache: Path) -> None:
    """Every moved point of an earlier frame lies (in 3D) on a line of the same class in the
    current frame (the line of the same track id when the cache has ids), where both are in
    view (2 m inside the ROI; the moved points sit on the earlier frame's float32 lines, so a
    few mm is the tolerance)."""
    dataset = MapDataset(av2_cache, normalize=False, dims=3, history=2, with_mask=False)
    cache = MapCache(av2_cache)
    x_min, y_min, x_max, y_max = CONFIG.roi
    checked = 0
    for index in range(2, len(dataset)):
        batch = batch_of(dataset, [index])
        current = cache[index]
        assert batch["history_valid"][0].tolist() == [True, True]
        for j in range(2):
            for n in np.flatnonzero(batch["history_instance_valid"][0, j].numpy()):
                class_id = int(batch["history_classes"][0, j, n])
                same = current.instance_class == class_id
                if "history_track_id" in batch:  # the same element: the same id
                    same &= current.instance_track_id == int(batch["history_track_id"][0, j, n])
                lines = [
                    current.instance_polyline[i].astype(np.float64) for i in np.flatnonzero(same)
                ]
                if not lines:  # the element left the view
                    continue
                for point in batch["history_points"][0, j, n].numpy().astype(np.float64):
                    x, y = point[:2]
                    if not (x_min + 2 < x < x_max - 2 and y_min + 2 < y < y_max - 2):
                        continue
                    gap = min(distance_to_line(point, line) for line in lines)
                    assert gap < 0.005, (index, j, n, gap)
                    checked += 1
    assert checked > 500


def test_first_frames_of_a_scene_are_invalid(av2_cache: Path) -> None:
    dataset = MapDataset(av2_cache, history=2, with_mask=False)
    batch = batch_of(dataset, [0, 1, 2])
    assert batch["history_valid"].tolist() == [[False, False], [True, False], [True, True]]
    assert not batch["history_instance_valid"][0].any()
    assert torch.equal(batch["history_pose"][0, 0], torch.eye(4, dtype=torch.float64))
    assert (batch["history_classes"][0] == -1).all()
    # The pose moves frame 1 into frame 2: its GT frames' relative transform.
    reader = dataset.history
    assert reader is not None
    expected = current_from_previous(reader.gt_from_global[2], reader.gt_from_global[1])
    assert np.array_equal(batch["history_pose"][2, 0].numpy(), expected)
    assert len(batch["history_polylines"]) == 3 and len(batch["history_polylines"][2]) == 2


def test_history_points_and_polylines_are_the_previous_frames_moved(av2_cache: Path) -> None:
    dataset = MapDataset(av2_cache, normalize=False, dims=3, history=1, with_mask=False)
    cache = MapCache(av2_cache)
    batch = batch_of(dataset, [3])
    earlier = cache[2]
    pose = batch["history_pose"][0, 0].numpy()
    count = earlier.num_instances
    assert batch["history_instance_valid"][0, 0].sum() == count
    moved = move_points(earlier.instance_points, pose).astype(np.float32)
    assert np.array_equal(batch["history_points"][0, 0, :count].numpy(), moved)
    assert batch["history_classes"][0, 0, :count].tolist() == earlier.instance_class.tolist()
    for line, tensor in zip(
        earlier.instance_polyline, batch["history_polylines"][0][0], strict=True
    ):
        assert np.array_equal(tensor.numpy(), move_points(line, pose).astype(np.float32))
    normalized = batch_of(MapDataset(av2_cache, history=1, with_mask=False), [3])
    x_min, _, x_max, _ = CONFIG.roi
    expected = (moved[..., 0].astype(np.float64) - x_min) / (x_max - x_min)
    got = normalized["history_points"][0, 0, :count, :, 0].numpy()
    assert np.abs(got - expected).max() < 1e-5


def test_history_follows_the_interval_selection(av2_cache: Path) -> None:
    dataset = MapDataset(av2_cache, interval=2, interval_scope="scene", history=1)
    reader = dataset.history
    assert reader is not None
    assert reader.previous[:, 0].tolist() == [-1, *range(len(dataset) - 1)]


def test_without_track_ids_the_id_keys_are_absent(tmp_path: Path) -> None:
    made = synthetic_samples(4, CONFIG, samples_per_scene=2, counts=(1, 1, 1), with_mask=False)
    cache = write_cache(
        tmp_path / "c", [replace(s, instance_track_id=None) for s in made], "synthetic"
    )
    dataset = MapDataset(cache, history=1, with_mask=False)
    assert dataset.history is not None and not dataset.history.has_track_ids
    assert "history_track_id" not in batch_of(dataset, [1])


def test_bad_history_is_refused(av2_cache: Path) -> None:
    with pytest.raises(ValueError, match="history"):
        MapDataset(av2_cache, history=-1)


@pytest.mark.skipif(
    TRACK_COLUMN not in COLUMN_NAMES, reason="this cache format has no instance_track_id column"
)
def test_track_ids_come_along(tmp_path: Path) -> None:
    samples = synthetic_samples(6, CONFIG, samples_per_scene=3, counts=(2, 1, 1), with_mask=False)
    with_ids = [
        replace(s, instance_track_id=np.arange(s.num_instances, dtype=np.int64) + 10 * i)
        for i, s in enumerate(samples)
    ]
    dataset = MapDataset(
        write_cache(tmp_path / "c", with_ids, "synthetic"), history=1, with_mask=False
    )
    assert dataset.history is not None and dataset.history.has_track_ids
    batch = batch_of(dataset, [1, 3])
    assert batch["history_track_id"][0, 0, :4].tolist() == [0, 1, 2, 3]
    assert (batch["history_track_id"][1] == -1).all()  # frame 3 starts scene 1
    assert batch["track_id"][0, :4].tolist() == [10, 11, 12, 13]


def test_reader_of_a_cache_opened_with_an_interval(av2_cache: Path) -> None:
    cache = MapCache(av2_cache, interval=3, interval_scope="scene")
    reader = HistoryReader(cache, 1)
    history = reader.read([1])
    assert history.valid.tolist() == [[True]]
    assert history.instance_start[-1] == cache[0].num_instances


def test_the_current_frames_are_those_of_a_plain_dataset(av2_cache: Path) -> None:
    """The batch and its previous frames come from one read; the batch part is unchanged."""
    plain = MapDataset(av2_cache)
    with_history = MapDataset(av2_cache, history=2)
    indices = [4, 0, 3, 3, 1]
    expected = batch_of(plain, indices)
    got = batch_of(with_history, indices)
    for key, value in expected.items():
        if torch.is_tensor(value):
            assert torch.equal(got[key], value), key
        else:
            assert got[key] == value, key
