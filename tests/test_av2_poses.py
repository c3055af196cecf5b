"""AV2 ego poses at sensor times: the synthetic logs have a pose row at every lidar and camera
timestamp, as real logs do; the converter takes that exact row, and where a log lacks one it
interpolates and says so in a warning with counts."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pyarrow.feather as feather
import pytest
from scipy.spatial.transform import Rotation, Slerp

from mapdata.converters.av2 import Av2Converter
from mapdata.converters.av2.frames import POSES_FILE, RING_CAMERAS, read_poses, sensor_timestamps
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.types import GTConfig, MapSample


def _convert(log_dir: Path) -> list[MapSample]:
    converter = Av2Converter(log_dir.parent.parent, log_dir.parent.name, GTConfig())
    (task,) = converter.list_tasks().tasks
    return [s for s in converter.convert_task(task, frozenset()) if isinstance(s, MapSample)]


def _sensor_stamps(log_dir: Path) -> np.ndarray:
    sensors = log_dir / "sensors"
    stamps = [sensor_timestamps(sensors / "lidar", ".feather")]
    stamps += [sensor_timestamps(sensors / "cameras" / c, ".jpg") for c in RING_CAMERAS]
    return np.concatenate(stamps)


def test_synthetic_logs_have_a_pose_row_at_every_sensor_timestamp(tmp_path: Path) -> None:
    log_dir = write_av2_log(tmp_path / "val", SyntheticAv2Log("log-a", seed=3, num_sweeps=5))
    stamps = _sensor_stamps(log_dir)
    assert len(stamps) == 5 + 7 * 10
    assert np.isin(stamps, read_poses(log_dir).timestamps_ns).all()


def test_the_converter_takes_the_exact_pose_rows_silently(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log_dir = write_av2_log(tmp_path / "val", SyntheticAv2Log("log-a", seed=3, num_sweeps=5))
    poses = read_poses(log_dir)
    row = {int(t): i for i, t in enumerate(poses.timestamps_ns)}
    with caplog.at_level(logging.WARNING):
        samples = _convert(log_dir)
    assert len(samples) == 5
    assert not [r for r in caplog.records if "interpolated" in r.getMessage()]
    for sample in samples:
        assert np.array_equal(sample.ego2global, poses.matrices[row[sample.timestamp_ns]])
        for camera in sample.cameras:
            assert np.array_equal(camera.ego2global, poses.matrices[row[camera.timestamp_ns]])


def test_without_exact_rows_the_poses_are_interpolated_and_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    log_dir = write_av2_log(tmp_path / "val", SyntheticAv2Log("log-a", seed=3, num_sweeps=5))
    path = log_dir / POSES_FILE
    table = feather.read_table(path)
    sensor = np.isin(table["timestamp_ns"].to_numpy(), _sensor_stamps(log_dir))
    feather.write_feather(table.filter(~sensor), path)  # the stream's own rows only
    poses = read_poses(log_dir)
    with caplog.at_level(logging.WARNING):
        samples = _convert(log_dir)
    messages = [r.getMessage() for r in caplog.records if "interpolated" in r.getMessage()]
    assert messages == [
        "log log-a: no pose row at the timestamp of 5 of 5 sweeps and 35 of 35 images: "
        "their ego poses are interpolated between the pose rows around them"
    ]
    stamps = poses.timestamps_ns
    for sample in samples:
        for t, matrix in [(sample.timestamp_ns, sample.ego2global)] + [
            (c.timestamp_ns, c.ego2global) for c in sample.cameras
        ]:
            hi = int(np.searchsorted(stamps, t))
            lo = hi - 1
            w = (t - stamps[lo]) / (stamps[hi] - stamps[lo])
            assert 0 < w < 1
            t0, t1 = poses.matrices[lo, :3, 3], poses.matrices[hi, :3, 3]
            np.testing.assert_allclose(matrix[:3, 3], t0 + w * (t1 - t0), atol=1e-9)
            pair = Rotation.from_matrix(poses.matrices[[lo, hi], :3, :3])
            np.testing.assert_allclose(
                matrix[:3, :3], Slerp([0, 1], pair)(w).as_matrix(), atol=1e-12
            )
