"""Issue 15's done-when on the real fixtures: `prepare_av2 --classes ...,centerline`.

The four real logs in poses mode at 10 Hz (640 frames): class 3 matches the literal reference on
every frame (same count, same order, the same points up to the cache's float32), and classes
0-2 are bit-identical to the three-class conversion (its pinned data hash).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache import MapCache
from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.converters.av2.log_map import load_log_map
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapClass
from tests.reference.av2 import reference_centerlines, reference_frame
from tests.reference.hashing import read_cache_table, table_data_hash, without_classes_from
from tests.test_data_hash import AV2_FIXTURE_HASH

pytestmark = pytest.mark.fixtures
FOUR = GTConfig(classes=ALL_CLASS_NAMES)


@pytest.mark.slow  # converts 640 real frames, then runs the literal reference on each (~30 s)
def test_four_class_fixture_conversion(av2_sensor_val: Path, tmp_path: Path) -> None:
    out = tmp_path / "av2"
    argv = ["--root", str(av2_sensor_val.parent), "--split", "val", "--out", str(out)]
    argv += ["--frames", "poses", "--hz", "10", "--workers", "1", "--shard-size", "200"]
    argv += ["--classes", ",".join(ALL_CLASS_NAMES)]
    assert prepare_av2(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["num_samples"] == 640

    # Classes 0-2 (instances and mask channels) are the three-class run's, bit for bit.
    three = without_classes_from(read_cache_table(out), MapClass.CENTERLINE, FOUR.raster_shape)
    assert table_data_hash(three) == AV2_FIXTURE_HASH

    # Class 3 is the literal reference's on every frame.
    log_maps = {}
    frames = centerlines = 0
    for sample in MapCache(out):
        if sample.scene_id not in log_maps:
            log_maps[sample.scene_id] = load_log_map(av2_sensor_val / sample.scene_id)
        patch, ego_from_city = reference_frame(sample.ego2global, FOUR.roi)
        reference = reference_centerlines(log_maps[sample.scene_id], patch, ego_from_city)
        is_centerline = sample.instance_class == MapClass.CENTERLINE
        ours = [line for line, c in zip(sample.instance_polyline, is_centerline, strict=True) if c]
        assert len(ours) == len(reference), sample.sample_id
        for mine, (_, theirs) in zip(ours, reference, strict=True):
            assert mine.shape == theirs.shape, sample.sample_id
            assert np.array_equal(mine, theirs.astype(np.float32)), sample.sample_id
        frames += 1
        centerlines += len(ours)
    assert frames == 640
    assert centerlines == 7744  # the baseline's count on these frames (issue 15)
