"""AV2 centerlines (docs/gt_rules.md, "Argoverse 2 rules" 4): av2's line, junctions, reference.

Synthetic logs with lane-change junctions exercise the path enumeration; the literal reference
(tests/reference/av2.py) is the judge. The real fixtures are compared frame by frame in
test_av2_centerlines_real.py.
"""

from __future__ import annotations

import itertools
import json
import logging
import warnings
from pathlib import Path

import numpy as np
import pytest
from av2.geometry.interpolate import interp_arc
from hypothesis import given, settings
from hypothesis import strategies as st

import mapdata.converters.av2.centerlines as centerlines_module
import mapdata.converters.av2.gt as gt_module
from mapdata.cli.prepare_av2 import main as prepare_av2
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


def _damaged_log(tmp_path: Path, edit, junctions: bool = True) -> Path:
    """A synthetic log whose map archive was `edit`ed as a JSON document; its split folder."""
    log = write_av2_log(tmp_path / "val", SyntheticAv2Log("log-d", seed=3, junctions=junctions))
    archive = find_map_archive(log)
    data = json.loads(archive.read_text())
    edit(list(data["lane_segments"].values()))
    archive.write_text(json.dumps(data))
    return tmp_path / "val"


def _run_prepare(split: Path, out: Path, *classes: str) -> int:
    argv = ["--root", str(split.parent), "--split", "val", "--out", str(out), "--workers", "1"]
    return prepare_av2([*argv, "--classes", ",".join(classes or ALL_CLASS_NAMES)])


@pytest.mark.parametrize(
    ("field", "value", "problem"),
    [
        ("successors", None, "None is not a list of lane segment ids"),
        ("predecessors", [1.5], "[1.5] is not a list of lane segment ids"),
        ("left_neighbor_id", "x", "'x' is not a lane segment id or null"),
    ],
)
def test_a_broken_lane_link_names_the_archive_and_the_segment(
    tmp_path: Path, capsys: pytest.CaptureFixture, field: str, value: object, problem: str
) -> None:
    segment = 0

    def damage(segments: list[dict]) -> None:
        nonlocal segment
        segment = segments[1]["id"]
        segments[1][field] = value

    split = _damaged_log(tmp_path, damage)
    assert _run_prepare(split, tmp_path / "cache") == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text
    archive = "log_map_archive_log-d____PIT_city_3.json"
    assert f"{archive} [log-d lane_segment {segment} {field}]" in text
    assert problem in text


def _flatten(segment: dict, side: str) -> None:
    """Every vertex of one boundary on its first: a boundary of zero length."""
    first = segment[side][0]
    segment[side] = [dict(first) for _ in segment[side]]


def test_zero_length_boundaries_warn_nothing_and_leave_the_gt_to_the_rule(tmp_path: Path) -> None:
    """Both boundaries of zero length: the lane polygon is invalid, so the lane is skipped (and
    named); its undefined centerline is computed without a numpy RuntimeWarning, and every
    frame's centerlines are the literal reference's."""

    def damage(segments: list[dict]) -> None:
        for segment in segments[:3]:
            _flatten(segment, "left_lane_boundary")
            _flatten(segment, "right_lane_boundary")

    split = _damaged_log(tmp_path, damage)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        samples = convert(split, FOUR)
    log_map = load_log_map(split / "log-d")
    assert len(LogIndex(log_map).invalid) == 3
    for sample in samples:
        patch, ego_from_city = reference_frame(sample.ego2global, FOUR.roi)
        reference = [line for _, line in reference_centerlines(log_map, patch, ego_from_city)]
        ours = centerlines_of(sample)
        assert len(ours) == len(reference), sample.sample_id
        for mine, theirs in zip(ours, reference, strict=True):
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-4)


def test_a_valid_lane_without_a_finite_centerline_names_the_segment(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    """One boundary of zero length, the other not: the lane polygon is valid but av2's midpoint
    line is NaN; the four classes fail the log naming the segment, the three convert."""
    segment = 0

    def damage(segments: list[dict]) -> None:
        nonlocal segment
        segment = segments[0]["id"]
        _flatten(segments[0], "left_lane_boundary")

    split = _damaged_log(tmp_path, damage)
    assert _run_prepare(split, tmp_path / "four") == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text and f"[log-d lane_segment {segment}]" in text
    assert "no finite centerline" in text
    assert _run_prepare(split, tmp_path / "three", *THREE.classes) == 0


def test_the_dedup_bound_names_the_log_and_the_frame(tmp_path: Path) -> None:
    """Every lane succeeds every later one: 845 paths per frame, under the path bound, but
    2,483 clipped lines whose de-duplication would compare 3 million pairs (tens of GiB and
    minutes before the bound): refused at once, naming the log and the frame."""

    def succeed_all(segments: list[dict]) -> None:
        ids = [segment["id"] for segment in segments]
        for k, segment in enumerate(segments):
            segment["successors"] = ids[k + 1 :]

    split = _damaged_log(tmp_path, succeed_all, junctions=False)
    converter = Av2Converter(split, "val", FOUR)
    (task,) = converter.list_tasks().tasks
    with pytest.raises(InputError, match=r"log-d/\d+\]: \d+ lines to de-duplicate") as caught:
        converter.convert_task(task, frozenset())
    assert "more than 100000 (MAX_DEDUP_PAIRS)" in str(caught.value)
    assert caught.value.path.endswith(".json")  # the log's map archive


@settings(max_examples=200, deadline=None)
@given(pairs=st.lists(st.integers(0, 120), max_size=30), bound=st.integers(1, 150))
def test_property_frame_runs_cover_the_frames_within_the_bound(
    pairs: list[int], bound: int
) -> None:
    runs = gt_module._frame_runs(np.array(pairs, np.int64), bound)
    assert runs[0][0] == 0 and runs[-1][1] == len(pairs)
    for (_, stop), (start, _) in itertools.pairwise(runs):
        assert stop == start
    for start, stop in runs:
        assert stop - start == 1 or sum(pairs[start:stop]) <= bound


def test_dedup_in_runs_of_frames_gives_the_gt_of_one_run(
    junction_split: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A bound that splits the log into many runs (a frame's pairs together) changes nothing."""
    whole = convert(junction_split, FOUR)
    monkeypatch.setattr(gt_module, "MAX_DEDUP_PAIRS", 400)
    runs = convert(junction_split, FOUR)
    assert len(whole) == len(runs)
    for a, b in zip(whole, runs, strict=True):
        assert np.array_equal(a.instance_points, b.instance_points)
