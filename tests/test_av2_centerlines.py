"""AV2 centerlines (docs/gt_rules.md, "Argoverse 2 rules" 4): av2's line, junctions, reference.

Synthetic logs with lane-change junctions exercise the path enumeration; the literal reference
(tests/reference/av2.py) is the judge. The real fixtures are compared frame by frame in
test_av2_centerlines_real.py.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from av2.geometry.interpolate import interp_arc
from hypothesis import given, settings
from hypothesis import strategies as st

import mapdata.converters.av2.centerlines as centerlines_module
from mapdata.converters.av2 import Av2Converter
from mapdata.converters.av2.centerlines import interp_arc_many, lane_centerlines
from mapdata.converters.av2.frames import read_poses
from mapdata.converters.av2.gt import log_instances
from mapdata.converters.av2.index import LogIndex
from mapdata.converters.av2.log_map import find_map_archive, load_log_map
from mapdata.errors import InputError
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapClass, MapSample
from tests.reference.av2 import reference_centerlines, reference_frame

FOUR = GTConfig(classes=ALL_CLASS_NAMES)
THREE = GTConfig()


def convert(split_dir: Path, config: GTConfig) -> list[MapSample]:
    converter = Av2Converter(split_dir, "val", config)
    (task,) = converter.list_tasks().tasks
    return [r for r in converter.convert_task(task, frozenset()) if isinstance(r, MapSample)]


@pytest.fixture(scope="module")
def junction_split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    split = tmp_path_factory.mktemp("av2") / "val"
    write_av2_log(split, SyntheticAv2Log("log-j", seed=11, num_sweeps=40, junctions=True))
    return split


def centerlines_of(sample: MapSample) -> list[np.ndarray]:
    return [
        line
        for cls, line in zip(sample.instance_class, sample.instance_polyline, strict=True)
        if cls == MapClass.CENTERLINE
    ]


# ----------------------------------------------------------------------------- centerline
polyline_points = st.lists(
    st.tuples(*[st.integers(-5000, 5000).map(lambda v: v / 100)] * 3),
    min_size=2,
    max_size=14,  # past 8 chords numpy's pairwise sum groups differently: covered
    unique=True,
)


@settings(max_examples=200, deadline=None)
@given(st.lists(polyline_points, min_size=1, max_size=6), st.integers(2, 12))
def test_batched_interp_arc_equals_av2_bit_for_bit(lines: list, num_points: int) -> None:
    arrays = [np.array(line, dtype=np.float64) for line in lines]
    ours = interp_arc_many(num_points, arrays)
    for mine, points in zip(ours, arrays, strict=True):
        assert np.array_equal(mine, interp_arc(num_points, points))


@pytest.mark.fixtures
def test_centerlines_equal_av2_get_lane_segment_centerline_on_fixtures(
    av2_sensor_val: Path,
) -> None:
    from av2.map.map_api import ArgoverseStaticMap

    checked = 0
    for log_dir in sorted(av2_sensor_val.iterdir()):
        log_map = load_log_map(log_dir)
        avm = ArgoverseStaticMap.from_json(find_map_archive(log_dir))
        ours = lane_centerlines(log_map.lane_left, log_map.lane_right)
        for segment, mine in zip(log_map.lane_segments, ours, strict=True):
            devkit = avm.get_lane_segment_centerline(segment.id)
            assert np.array_equal(mine, devkit.round(3)), segment.id
            checked += 1
    assert checked > 500


# ----------------------------------------------------------------------------- junctions
def test_junctions_give_forks_and_merges(junction_split: Path) -> None:
    log_map = load_log_map(junction_split / "log-j")
    forks = [s for s in log_map.lane_segments if len(s.successors) >= 2]
    merges = [s for s in log_map.lane_segments if len(s.predecessors) >= 2]
    assert len(forks) >= 3 and len(merges) >= 3


def test_junction_frames_match_the_literal_reference(junction_split: Path) -> None:
    samples = convert(junction_split, FOUR)
    log_map = load_log_map(junction_split / "log-j")
    most = 0
    for sample in samples:
        patch, ego_from_city = reference_frame(sample.ego2global, FOUR.roi)
        reference = [line for _, line in reference_centerlines(log_map, patch, ego_from_city)]
        ours = centerlines_of(sample)
        assert len(ours) == len(reference), sample.sample_id
        for mine, theirs in zip(ours, reference, strict=True):
            assert mine.shape == theirs.shape
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-4)  # float32 in the cache
        most = max(most, len(ours))
    assert most >= 5  # the junction's forks and merges give several chains


def test_centerlines_come_last_and_leave_the_other_classes_unchanged(junction_split: Path) -> None:
    four, three = convert(junction_split, FOUR), convert(junction_split, THREE)
    assert len(four) == len(three)
    for a, b in zip(four, three, strict=True):
        classes = a.instance_class.tolist()
        assert classes == sorted(classes)  # dividers, crossings, boundaries, centerlines
        below = a.instance_class < MapClass.CENTERLINE
        assert np.array_equal(a.instance_class[below], b.instance_class)
        assert np.array_equal(a.instance_points[below], b.instance_points)
        assert all(
            np.array_equal(x, y)
            for x, y in zip(
                [p for p, k in zip(a.instance_polyline, below, strict=True) if k],
                b.instance_polyline,
                strict=True,
            )
        )
        assert a.mask.shape[0] == 4 and np.array_equal(a.mask[:3], b.mask)
        assert MapClass.CENTERLINE not in b.instance_class
    assert sum(len(centerlines_of(s)) for s in four) > 0


def test_a_frame_alone_equals_the_frame_in_a_batch(junction_split: Path) -> None:
    log_map = load_log_map(junction_split / "log-j")
    frames = read_poses(junction_split / "log-j").matrices[::37]
    batched = log_instances(LogIndex(log_map), frames, FOUR)
    for pose, together in zip(frames, batched, strict=True):
        (alone,) = log_instances(LogIndex(log_map), pose[None], FOUR)
        assert [i.class_id for i in alone] == [i.class_id for i in together]
        assert all(
            np.array_equal(a.polyline, b.polyline) for a, b in zip(alone, together, strict=True)
        )


def test_conversion_is_deterministic(junction_split: Path) -> None:
    a, b = convert(junction_split, FOUR), convert(junction_split, FOUR)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.instance_class, y.instance_class)
        assert np.array_equal(x.instance_points, y.instance_points)


# ----------------------------------------------------------------------------- bad input
def test_a_successor_missing_from_the_map_is_skipped_counted_and_named(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    clean = write_av2_log(tmp_path / "a" / "val", SyntheticAv2Log("log-m", seed=3, junctions=True))
    broken = write_av2_log(tmp_path / "b" / "val", SyntheticAv2Log("log-m", seed=3, junctions=True))
    archive = find_map_archive(broken)
    data = json.loads(archive.read_text())
    first = next(iter(data["lane_segments"].values()))
    first["successors"].append(77_777_777)
    first["predecessors"].append(88_888_888)
    archive.write_text(json.dumps(data))
    with caplog.at_level(logging.WARNING):
        broken_samples = convert(broken.parent, FOUR)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(
        "skipped 2 lane links" in w
        and f"lane_segment {first['id']} successor 77777777" in w
        and f"lane_segment {first['id']} predecessor 88888888" in w
        for w in warnings
    ), warnings
    assert LogIndex(load_log_map(broken)).missing_links == [
        f"lane_segment {first['id']} predecessor 88888888",
        f"lane_segment {first['id']} successor 77777777",
    ]
    for a, b in zip(convert(clean.parent, FOUR), broken_samples, strict=True):
        assert np.array_equal(a.instance_points, b.instance_points)  # the link changes nothing


def test_a_frame_past_the_path_bound_fails_its_log_naming_the_frame(
    junction_split: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(centerlines_module, "MAX_PATHS", 2)
    converter = Av2Converter(junction_split, "val", FOUR)
    (task,) = converter.list_tasks().tasks
    with pytest.raises(InputError, match=r"log-j/\d+\]: more than 2 root-to-leaf") as caught:
        converter.convert_task(task, frozenset())
    assert caught.value.path.endswith(".json")  # the log's map archive
    three = Av2Converter(junction_split, "val", THREE)  # no centerlines: no enumeration of them
    assert len(three.convert_task(task, frozenset())) > 0
