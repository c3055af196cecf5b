"""The AV2 converter on synthetic sensor logs: frames, cameras, discards, bad input, parity."""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest
import shapely

from mapdata.converters.av2 import Av2Converter
from mapdata.converters.av2.frames import (
    CAMERA_TOLERANCE_NS,
    RING_CAMERAS,
    read_poses,
    sensor_timestamps,
)
from mapdata.converters.av2.log_map import find_map_archive, load_log_map
from mapdata.converters.av2.logs import FAILED_LOGS, list_logs
from mapdata.errors import InputError
from mapdata.geometry import roi_box
from mapdata.geometry_batch import transform_points_se3
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.types import Discard, GTConfig, MapClass, MapSample
from tests.reference.av2 import reference_instances

CONFIG = GTConfig()


def tree_digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def convert(log_dir: Path, frames: str = "sensor", **kwargs: object) -> list:
    converter = Av2Converter(
        log_dir.parent.parent, log_dir.parent.name, CONFIG, frames=frames, **kwargs
    )
    (task,) = [t for t in converter.list_tasks().tasks if t.scene_id == log_dir.name]
    return converter.convert_task(task, frozenset())


@pytest.fixture
def split_dir(tmp_path: Path) -> Path:
    return tmp_path / "av2" / "val"


def test_writer_is_deterministic_from_the_seed(tmp_path: Path) -> None:
    a = write_av2_log(tmp_path / "a", SyntheticAv2Log("log-1", seed=7, num_sweeps=3))
    b = write_av2_log(tmp_path / "b", SyntheticAv2Log("log-1", seed=7, num_sweeps=3))
    c = write_av2_log(tmp_path / "c", SyntheticAv2Log("log-1", seed=8, num_sweeps=3))
    assert tree_digest(a) == tree_digest(b)
    assert tree_digest(a) != tree_digest(c)


def test_sensor_frames_carry_seven_cameras_and_the_lidar_calibration(split_dir: Path) -> None:
    log_dir = write_av2_log(split_dir, SyntheticAv2Log("log-a", seed=1, num_sweeps=6))
    results = convert(log_dir)
    sweeps = sensor_timestamps(log_dir / "sensors" / "lidar", ".feather")
    assert [r.timestamp_ns for r in results] == sweeps.tolist()
    for sample in results:
        assert isinstance(sample, MapSample)
        assert sample.sample_id == f"log-a/{sample.timestamp_ns}"
        assert sample.scene_id == "log-a" and sample.location == "PIT" and sample.dataset == "av2"
        assert [c.name for c in sample.cameras] == list(RING_CAMERAS)
        for camera in sample.cameras:
            assert (split_dir.parent / camera.path).is_file()  # relative to the dataset root
            assert camera.path.startswith("val/log-a/sensors/cameras/")
            assert abs(camera.timestamp_ns - sample.timestamp_ns) <= CAMERA_TOLERANCE_NS
            assert camera.intrinsics.shape == (3, 3) and camera.cam2ego.shape == (4, 4)
            assert (camera.width, camera.height) in ((2048, 1550), (1550, 2048))
        assert sample.lidar2ego[2, 3] == pytest.approx(1.64)  # up_lidar, not the identity
        classes = set(sample.instance_class.tolist())
        assert {MapClass.DIVIDER, MapClass.BOUNDARY} <= classes


def test_sensor_timestamps_read_the_names_and_name_the_first_misnamed_file(
    tmp_path: Path,
) -> None:
    for name in ("30.jpg", "100.jpg", "2.jpg", "7.jpeg", "notes.txt"):
        (tmp_path / name).touch()
    (tmp_path / "5.jpg").mkdir()  # a matching folder counts as glob("*.jpg") counted it
    assert sensor_timestamps(tmp_path, ".jpg").tolist() == [2, 5, 30, 100]
    assert sensor_timestamps(tmp_path / "absent", ".jpg").tolist() == []
    for name in ("b-.jpg", "a.jpg"):
        (tmp_path / name).touch()
    with pytest.raises(InputError, match=r"/a\.jpg \[.*\]: file name is not a nanosecond"):
        sensor_timestamps(tmp_path, ".jpg")


def test_sensor_frame_paths_are_relative_to_the_dataset_root(split_dir: Path) -> None:
    log_dir = write_av2_log(split_dir, SyntheticAv2Log("log-p", seed=4, num_sweeps=3))
    root = split_dir.parent
    for sample in convert(log_dir):
        lidar = log_dir / "sensors" / "lidar" / f"{sample.timestamp_ns}.feather"
        assert sample.lidar_path == lidar.relative_to(root).as_posix()
        for camera in sample.cameras:
            image = log_dir / "sensors" / "cameras" / camera.name / f"{camera.timestamp_ns}.jpg"
            assert camera.path == image.relative_to(root).as_posix()


def test_missing_images_are_counted_discards(split_dir: Path) -> None:
    spec = SyntheticAv2Log(
        "log-b",
        seed=2,
        num_sweeps=6,
        missing_images={"ring_side_left": [1], "ring_rear_right": [4]},
    )
    results = convert(write_av2_log(split_dir, spec))
    discards = [r for r in results if isinstance(r, Discard)]
    assert [d.reason for d in discards] == ["missing_camera", "missing_camera"]
    sweeps = sensor_timestamps(split_dir / "log-b" / "sensors" / "lidar", ".feather")
    assert [d.sample_id for d in discards] == [f"log-b/{sweeps[1]}", f"log-b/{sweeps[4]}"]
    assert sum(isinstance(r, MapSample) for r in results) == 4
    assert [int(r.sample_id.split("/")[1]) for r in results] == sweeps.tolist()  # time order


def test_pose_gap_frames_are_counted_discards_in_both_modes(split_dir: Path) -> None:
    spec = SyntheticAv2Log("log-c", seed=3, num_sweeps=10, pose_gap_s=(0.30, 0.62))
    log_dir = write_av2_log(split_dir, spec)
    for mode in ("sensor", "poses"):
        results = convert(log_dir, frames=mode)
        gaps = [r for r in results if isinstance(r, Discard)]
        assert gaps and all(d.reason == "pose_gap" for d in gaps), mode
        assert sum(isinstance(r, MapSample) for r in results) >= 5


def test_poses_mode_takes_one_frame_per_tick_at_the_nearest_pose(split_dir: Path) -> None:
    log_dir = write_av2_log(split_dir, SyntheticAv2Log("log-d", seed=4, num_sweeps=8))
    samples = convert(log_dir, frames="poses", hz=5.0)
    poses = read_poses(log_dir)
    stamps = [s.timestamp_ns for s in samples]
    assert set(stamps) <= set(poses.timestamps_ns.tolist())
    assert np.all(np.abs(np.diff(stamps) - 200_000_000) < 10_000_000)
    assert all(s.cameras == [] for s in samples)


def test_fast_path_matches_the_literal_reference(split_dir: Path) -> None:
    log_dir = write_av2_log(split_dir, SyntheticAv2Log("log-e", seed=5, num_sweeps=12))
    log_map, poses = load_log_map(log_dir), read_poses(log_dir)
    samples = convert(log_dir, frames="poses", hz=20.0)
    merged = 0
    crossings = shapely.polygons(np.array(log_map.crossing_rings))
    for sample in samples:
        pose = poses.matrices[poses.timestamps_ns.tolist().index(sample.timestamp_ns)]
        to_ego = functools.partial(transform_points_se3, matrix=np.linalg.inv(pose))
        in_view = shapely.transform(crossings, to_ego, include_z=True)
        inside = shapely.contains(roi_box(CONFIG.roi, -0.2), in_view).tolist()
        far_away = not shapely.intersects(roi_box(CONFIG.roi), in_view[2])
        reference = reference_instances(log_map, pose, CONFIG.roi)
        assert sample.instance_class.tolist() == [c for c, _ in reference]
        for ours, (_, theirs) in zip(sample.instance_polyline, reference, strict=True):
            np.testing.assert_allclose(ours, theirs, atol=1e-4)  # float32 storage
        # The overlapping pair wholly in view, the third out of it, one outline: merged.
        outlines = int((sample.instance_class == MapClass.PED_CROSSING).sum())
        merged += int(inside[0] and inside[1] and far_away and outlines == 1)
    assert merged > 0


def test_conversion_is_deterministic_and_respects_skip_ids(split_dir: Path) -> None:
    log_dir = write_av2_log(split_dir, SyntheticAv2Log("log-f", seed=6, num_sweeps=5))
    first, second = convert(log_dir), convert(log_dir)
    for a, b in zip(first, second, strict=True):
        assert a.sample_id == b.sample_id
        assert np.array_equal(a.instance_points, b.instance_points)
        assert np.array_equal(a.mask, b.mask)
    converter = Av2Converter(split_dir.parent, "val", CONFIG)
    (task,) = converter.list_tasks().tasks
    skipped = converter.convert_task(task, frozenset({first[0].sample_id, first[2].sample_id}))
    assert [s.sample_id for s in skipped] == [first[i].sample_id for i in (1, 3, 4)]


def test_root_may_be_the_dataset_root_or_the_split_folder(split_dir: Path) -> None:
    write_av2_log(split_dir, SyntheticAv2Log("log-g", seed=7, num_sweeps=2))
    write_av2_log(split_dir, SyntheticAv2Log(FAILED_LOGS[0], seed=8, num_sweeps=2))
    from_root = list_logs(split_dir.parent, "val")
    from_split = list_logs(split_dir, "val")
    assert [p.name for p in from_root.log_dirs] == [p.name for p in from_split.log_dirs]
    assert [p.name for p in from_root.log_dirs] == ["log-g"]
    assert from_root.excluded == (FAILED_LOGS[0],)
    assert from_split.dataset_root == split_dir.parent
    everything = list_logs(split_dir, "val", include_failed_logs=True)
    assert sorted(p.name for p in everything.log_dirs) == sorted(["log-g", FAILED_LOGS[0]])
    with pytest.raises(InputError, match="neither a split folder"):
        list_logs(split_dir.parent, "train")


# ----------------------------------------------------------------------------- bad input
@pytest.fixture
def good_log(split_dir: Path) -> Path:
    return write_av2_log(split_dir, SyntheticAv2Log("log-bad", seed=9, num_sweeps=3))


def expect_input_error(log_dir: Path, *fragments: str, frames: str = "sensor") -> None:
    with pytest.raises(InputError) as caught:
        convert(log_dir, frames=frames)
    message = str(caught.value)
    assert "log-bad" in message
    for fragment in fragments:
        assert fragment in message


def test_missing_map_archive(good_log: Path) -> None:
    find_map_archive(good_log).unlink()
    expect_input_error(good_log, "map", "no map archive")


def test_two_map_archives(good_log: Path) -> None:
    archive = find_map_archive(good_log)
    (archive.parent / "log_map_archive_other.json").write_bytes(archive.read_bytes())
    expect_input_error(good_log, "2 map archives", "log_map_archive_other.json")


def test_malformed_json(good_log: Path) -> None:
    archive = find_map_archive(good_log)
    archive.write_text(archive.read_text()[:-40])
    expect_input_error(good_log, archive.name, "malformed JSON")


def test_nan_coordinate_names_the_record(good_log: Path) -> None:
    archive = find_map_archive(good_log)
    data = json.loads(archive.read_text())
    first = next(iter(data["lane_segments"].values()))
    first["left_lane_boundary"][1]["y"] = float("nan")
    archive.write_text(json.dumps(data))  # Python writes NaN, as a broken exporter would
    expect_input_error(good_log, archive.name, f"lane_segment {first['id']}", "non-finite")


def test_empty_drivable_areas(good_log: Path) -> None:
    archive = find_map_archive(good_log)
    data = json.loads(archive.read_text())
    data["drivable_areas"] = {}
    archive.write_text(json.dumps(data))
    expect_input_error(good_log, "empty drivable_areas")


def test_a_log_without_a_single_frame(good_log: Path) -> None:
    for sweep in (good_log / "sensors" / "lidar").iterdir():
        sweep.unlink()
    expect_input_error(good_log, "no lidar sweeps")
    poses = good_log / "city_SE3_egovehicle.feather"
    feather.write_feather(feather.read_table(poses).slice(0, 0), poses)
    expect_input_error(good_log, "city_SE3_egovehicle.feather", "no poses", frames="poses")


def test_missing_calibration_in_sensor_mode(good_log: Path) -> None:
    for path in sorted((good_log / "calibration").iterdir()):
        path.unlink()
    (good_log / "calibration").rmdir()
    expect_input_error(good_log, "calibration folder missing")
    assert all(isinstance(r, MapSample) for r in convert(good_log, frames="poses"))


def test_nan_pose(good_log: Path) -> None:
    path = good_log / "city_SE3_egovehicle.feather"
    table = feather.read_table(path)
    tx = table["tx_m"].to_numpy().copy()
    tx[5] = np.nan
    table = table.set_column(table.column_names.index("tx_m"), "tx_m", pa.array(tx))
    feather.write_feather(table, path)
    expect_input_error(good_log, "row 5", "non-finite")


def test_zero_quaternion_pose_names_the_file_and_row(good_log: Path) -> None:
    path = good_log / "city_SE3_egovehicle.feather"
    table = feather.read_table(path)
    for column in ("qw", "qx", "qy", "qz"):
        values = table[column].to_numpy().copy()
        values[3] = 0.0
        table = table.set_column(table.column_names.index(column), column, pa.array(values))
    feather.write_feather(table, path)
    expect_input_error(good_log, "city_SE3_egovehicle.feather", "row 3", "zero quaternion")


def test_float_timestamps_are_refused_not_cast(good_log: Path) -> None:
    path = good_log / "city_SE3_egovehicle.feather"
    table = feather.read_table(path)
    stamps = table["timestamp_ns"].to_numpy().astype(np.float64)
    index = table.column_names.index("timestamp_ns")
    feather.write_feather(table.set_column(index, "timestamp_ns", pa.array(stamps)), path)
    expect_input_error(good_log, "city_SE3_egovehicle.feather", "timestamp_ns", "integer")


def test_an_invalid_polygon_is_counted_and_named(
    good_log: Path, caplog: pytest.LogCaptureFixture
) -> None:
    archive = find_map_archive(good_log)
    data = json.loads(archive.read_text())
    area = next(iter(data["drivable_areas"].values()))
    points = area["area_boundary"]
    # A bow tie: swap two vertices of the ring, so its edges cross.
    points[1], points[2] = points[2], points[1]
    archive.write_text(json.dumps(data))
    with caplog.at_level("WARNING"):
        samples = convert(good_log, frames="poses")
    assert samples and all(isinstance(s, MapSample) for s in samples)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(f"drivable_area {area['id']}" in w and "invalid" in w for w in warnings)


def test_folders_that_hold_no_log_are_named(split_dir: Path) -> None:
    write_av2_log(split_dir, SyntheticAv2Log("log-g", seed=7, num_sweeps=2))
    (split_dir / "empty-log").mkdir()
    listing = list_logs(split_dir.parent, "val")
    assert [p.name for p in listing.log_dirs] == ["log-g"]
    assert listing.not_logs == ("empty-log",)
    assert listing.notes() == ("skipped 1 folders that hold no log (empty-log)",)


def test_a_split_folder_given_as_root_must_match_the_split(split_dir: Path) -> None:
    write_av2_log(split_dir, SyntheticAv2Log("log-g", seed=7, num_sweeps=2))
    with pytest.raises(InputError, match="this split folder is 'val', not 'train'"):
        list_logs(split_dir, "train")
