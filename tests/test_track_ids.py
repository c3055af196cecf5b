"""Track ids (docs/tracks.md): the rule on crafted scenes, and the converters' ids do not depend
on workers, resumes or task order."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cache.reader import MapCache
from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
from mapdata.converters.track_ids import planar_world_lines, scene_track_ids
from mapdata.geometry import Frame
from mapdata.types import MapClass, MapSample

WORLD = planar_world_lines("ego")


def pose(x: float, y: float, yaw: float) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    matrix[:2, 3] = (x, y)
    return matrix


def frame(
    ego2global: np.ndarray,
    lines: list[np.ndarray],
    classes: list[int],
    origin: str = "ego",
    lidar2ego: np.ndarray | None = None,
) -> MapSample:
    """A sample whose instances are these world-frame lines, moved into its GT frame."""
    lidar2ego = np.eye(4) if lidar2ego is None else lidar2ego
    gt = Frame.from_pose(ego2global, origin, lidar2ego)
    local = []
    for line in lines:
        xy = gt.to_frame_xy(line)
        local.append(np.concatenate([xy, np.zeros((len(xy), 1))], axis=1).astype(np.float32))
    return MapSample(
        sample_id=f"s{len(lines)}",
        dataset="t",
        split="val",
        scene_id="scene",
        location="here",
        timestamp_ns=0,
        ego2global=ego2global,
        lidar2ego=lidar2ego,
        cameras=[],
        instance_class=np.asarray(classes, np.int8),
        instance_closed=np.zeros(len(lines), bool),
        instance_polyline=local,
    )


def segment(x0: float, x1: float, y: float) -> np.ndarray:
    return np.array([[x0, y], [(x0 + x1) / 2, y], [x1, y]])


@settings(max_examples=40, deadline=None)
@given(
    steps=st.lists(st.floats(1.0, 20.0), min_size=2, max_size=8),
    yaws=st.lists(st.floats(-math.pi, math.pi), min_size=8, max_size=8),
    origin=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
    num_lines=st.integers(1, 6),
    order_seed=st.integers(0, 1000),
    gt_origin=st.sampled_from(["ego", "lidar"]),
    mount_yaw=st.floats(-math.pi, math.pi),
)
def test_a_static_element_keeps_one_id_and_different_elements_never_share_one(
    steps: list[float],
    yaws: list[float],
    origin: tuple[float, float],
    num_lines: int,
    order_seed: int,
    gt_origin: str,
    mount_yaw: float,
) -> None:
    """Parallel lines 2 m apart seen through a 40 m window moving along them, from ego poses
    of any heading, GT in the ego or a lidar frame of any mounting, instances in any order:
    each line has one id, each id one line."""
    rng = np.random.default_rng(order_seed)
    ox, oy = origin
    starts = np.concatenate([[0.0], np.cumsum(steps)])
    samples, owners = [], []
    for f, start in enumerate(starts):
        order = rng.permutation(num_lines)
        lines = [segment(ox + start, ox + start + 40.0, oy + 2.0 * k) for k in order]
        ego = pose(ox + start + 20.0, oy + 1.0, yaws[f % len(yaws)])
        lidar = pose(1.0, -0.5, mount_yaw)
        samples.append(frame(ego, lines, [MapClass.DIVIDER] * num_lines, gt_origin, lidar))
        owners.append(order)
    ids = scene_track_ids(samples, planar_world_lines(gt_origin))
    line_of_id: dict[int, int] = {}
    for frame_ids, order in zip(ids, owners, strict=True):
        assert len(set(frame_ids.tolist())) == num_lines
        for track, line in zip(frame_ids.tolist(), order.tolist(), strict=True):
            assert line_of_id.setdefault(track, line) == line
    assert sorted(line_of_id) == list(range(num_lines))


def test_ids_open_in_first_appearance_order_and_classes_never_share() -> None:
    lines = [segment(0, 30, 0), segment(0, 30, 0), segment(0, 30, 5)]
    classes = [MapClass.DIVIDER, MapClass.BOUNDARY, MapClass.DIVIDER]
    ids = scene_track_ids([frame(pose(10, 0, 0), lines, classes)] * 2, WORLD)
    assert [i.tolist() for i in ids] == [[0, 1, 2], [0, 1, 2]]


def test_two_coincident_instances_of_one_class_get_two_ids_every_frame() -> None:
    lines = [segment(0, 30, 0), segment(0, 30, 0)]
    samples = [frame(pose(x, 0, 0), lines, [MapClass.DIVIDER] * 2) for x in (0.0, 3.0, 6.0)]
    assert [i.tolist() for i in scene_track_ids(samples, WORLD)] == [[0, 1]] * 3


def u_shape() -> np.ndarray:
    """A U of two 20 m arms along x joined at x = 20 by a 10 m base."""
    return np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 10.0], [0.0, 10.0]])


def test_a_split_keeps_the_id_on_the_larger_overlap_and_the_rest_opens_new_ids() -> None:
    whole = frame(pose(10, 5, 0), [u_shape()], [MapClass.BOUNDARY])
    # The base leaves the view: two arms, the lower one longer.
    arms = [np.array([[0.0, 10.0], [12.0, 10.0]]), np.array([[0.0, 0.0], [16.0, 0.0]])]
    split = frame(pose(5, 5, 0), arms, [MapClass.BOUNDARY] * 2)
    assert [i.tolist() for i in scene_track_ids([whole, split], WORLD)] == [[0], [1, 0]]


def test_a_merge_continues_one_id_and_a_later_split_gives_the_rested_id_back() -> None:
    arms = [np.array([[0.0, 10.0], [12.0, 10.0]]), np.array([[0.0, 0.0], [16.0, 0.0]])]
    split = frame(pose(5, 5, 0), arms, [MapClass.BOUNDARY] * 2)
    whole = frame(pose(10, 5, 0), [u_shape()], [MapClass.BOUNDARY])
    ids = scene_track_ids([split, whole, split], WORLD)
    assert [i.tolist() for i in ids] == [[0, 1], [1], [0, 1]]


def test_an_element_that_leaves_and_comes_back_over_its_last_seen_part_keeps_its_id() -> None:
    crossing = [np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 6.0], [0.0, 6.0], [0.0, 0.0]])]
    seen = frame(pose(0, 0, 0), crossing, [MapClass.PED_CROSSING])
    empty = frame(pose(200, 0, 0), [], [])
    other = frame(pose(100, 0, 0), [segment(90, 110, 0)], [MapClass.PED_CROSSING])
    ids = scene_track_ids([seen, empty, other, seen], WORLD)
    assert [i.tolist() for i in ids] == [[0], [], [1], [0]]


def test_a_short_piece_that_slides_along_its_element_faster_than_its_length_keeps_its_id() -> None:
    """A boundary seen only in a ROI corner: each frame's 0.6 m piece starts 1 m (the ego's
    motion) after the last one, so consecutive pieces never overlap."""
    samples = [
        frame(pose(x, 0, 0), [segment(x - 29.0, x - 28.4, 14.5)], [MapClass.BOUNDARY])
        for x in np.arange(6) * 1.0
    ]
    assert [i.tolist() for i in scene_track_ids(samples, WORLD)] == [[0]] * 6
    # Standing still, a piece 5 m further along is another element.
    still = [frame(pose(0, 0, 0), [segment(x, x + 0.6, 14.5)], [MapClass.BOUNDARY]) for x in (0, 5)]
    assert [i.tolist() for i in scene_track_ids(still, WORLD)] == [[0], [1]]


def test_an_element_that_comes_back_elsewhere_gets_a_new_id() -> None:
    first = frame(pose(0, 0, 0), [segment(0, 20, 0)], [MapClass.DIVIDER])
    later = frame(pose(0, 0, 0), [segment(25, 45, 0)], [MapClass.DIVIDER])
    assert [i.tolist() for i in scene_track_ids([first, later], WORLD)] == [[0], [1]]


# ----------------------------------------------------------------------------- converters
def _convert(root: Path, out: Path, *extra: str) -> dict[str, list[int]]:
    argv = ["--root", str(root), "--version", "v1.0-mini", "--split", "mini_train"]
    argv += ["--out", str(out), "--shard-size", "5", *extra]
    assert prepare_nuscenes(argv) == 0
    return {s.sample_id: s.instance_track_id.tolist() for s in MapCache(out)}


@pytest.fixture(scope="module")
def nuscenes_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mapdata.synthetic.nuscenes import write_nuscenes

    root = tmp_path_factory.mktemp("nus")
    write_nuscenes(root, num_scenes=3, samples_per_scene=6, seed=21, mask_resolution=None)
    return root


@pytest.mark.slow  # three small nuScenes conversions (~10 s)
def test_ids_do_not_depend_on_workers_or_on_an_interrupted_and_resumed_run(
    nuscenes_root: Path, tmp_path: Path
) -> None:
    one = _convert(nuscenes_root, tmp_path / "one", "--workers", "1")
    two = _convert(nuscenes_root, tmp_path / "two", "--workers", "2")
    assert one == two
    assert len(one) == 12 and sum(map(len, one.values())) > 12
    # A run stopped after 8 samples leaves a scene partly cached; the rerun completes it.
    _convert(nuscenes_root, tmp_path / "resumed", "--workers", "1", "--limit", "8")
    assert len(MapCache(tmp_path / "resumed")) == 8
    assert _convert(nuscenes_root, tmp_path / "resumed", "--workers", "1") == one


@pytest.mark.slow  # converts the scenes in both orders (~5 s)
def test_ids_do_not_depend_on_the_order_scenes_are_converted_in(nuscenes_root: Path) -> None:
    from mapdata.converters.nuscenes.converter import NuScenesConverter
    from mapdata.types import GTConfig

    converter = NuScenesConverter(
        nuscenes_root, "v1.0-mini", "mini_train", GTConfig(origin="lidar")
    )
    tasks = list(converter.list_tasks().tasks)

    def ids(order: list) -> dict[str, list[int]]:
        return {
            r.sample_id: r.instance_track_id.tolist()
            for task in order
            for r in converter.convert_task(task, frozenset())
            if isinstance(r, MapSample)
        }

    assert ids(tasks) == ids(tasks[::-1])


@pytest.mark.slow  # converts one scene twice (~3 s)
def test_a_partly_cached_scene_gets_the_ids_of_a_whole_conversion(nuscenes_root: Path) -> None:
    from mapdata.converters.nuscenes.converter import NuScenesConverter
    from mapdata.types import GTConfig

    converter = NuScenesConverter(
        nuscenes_root, "v1.0-mini", "mini_train", GTConfig(origin="lidar")
    )
    task = converter.list_tasks().tasks[0]
    whole = [r for r in converter.convert_task(task, frozenset()) if isinstance(r, MapSample)]
    for cached in range(1, len(whole)):
        skip = frozenset(s.sample_id for s in whole[:cached])
        rest = converter.convert_task(task, skip)
        assert [r.sample_id for r in rest] == [s.sample_id for s in whole[cached:]]
        for got, want in zip(rest, whole[cached:], strict=True):
            assert got.instance_track_id.tolist() == want.instance_track_id.tolist()


def test_a_partly_cached_av2_log_gets_the_ids_of_a_whole_conversion(tmp_path: Path) -> None:
    from mapdata.converters.av2.converter import Av2Converter
    from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
    from mapdata.types import GTConfig

    write_av2_split(tmp_path / "av2", "val", [SyntheticAv2Log("log-t", seed=4, num_sweeps=40)])
    converter = Av2Converter(tmp_path / "av2", "val", GTConfig())
    task = converter.list_tasks().tasks[0]
    whole = [r for r in converter.convert_task(task, frozenset()) if isinstance(r, MapSample)]
    assert sum(s.num_instances for s in whole) > len(whole)
    for cached in (1, len(whole) // 2, len(whole) - 1):
        skip = frozenset(s.sample_id for s in whole[:cached])
        rest = [r for r in converter.convert_task(task, skip) if isinstance(r, MapSample)]
        assert [r.sample_id for r in rest] == [s.sample_id for s in whole[cached:]]
        for got, want in zip(rest, whole[cached:], strict=True):
            assert got.instance_track_id.tolist() == want.instance_track_id.tolist()
    assert converter.convert_task(task, frozenset(s.sample_id for s in whole)) == []
