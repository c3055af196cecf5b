"""The track-id assignment gives exactly the ids of the old algorithm (a literal copy in
tests/reference/track_ids.py) on random scenes: random polylines of the three classes seen
through a square window that moves and turns, pieces cut by the window, instances shuffled,
some repeated; and the AV2 world lines and the lengths kept per line are the same floats as
line by line."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.converters.track_ids import (
    _kept_lengths,
    planar_world_lines,
    scene_track_ids,
    se3_world_lines,
)
from mapdata.geometry import Frame
from mapdata.types import MapSample
from tests.reference.track_ids import (
    lines_of,
    reference_scene_track_ids,
    reference_se3_world_lines,
)

WINDOW_M = 30.0


def pose(x: float, y: float, yaw: float, z: float = 0.0, tilt: float = 0.0) -> np.ndarray:
    """ego2global: yaw about z, then a small roll `tilt` about x."""
    yaw_m = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    )
    roll = np.array(
        [[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)], [0, math.sin(tilt), math.cos(tilt)]]
    )
    matrix = np.eye(4)
    matrix[:3, :3] = yaw_m @ roll
    matrix[:3, 3] = (x, y, z)
    return matrix


def sample(ego2global: np.ndarray, lines: list[np.ndarray], classes: list[int]) -> MapSample:
    gt = Frame.from_pose(ego2global, "ego", np.eye(4))
    local = [
        np.concatenate([gt.to_frame_xy(line), np.zeros((len(line), 1))], axis=1).astype(np.float32)
        for line in lines
    ]
    return MapSample(
        sample_id="s",
        dataset="t",
        split="val",
        scene_id="scene",
        location="here",
        timestamp_ns=0,
        ego2global=ego2global,
        lidar2ego=np.eye(4),
        cameras=[],
        instance_class=np.asarray(classes, np.int8),
        instance_closed=np.zeros(len(lines), bool),
        instance_polyline=local,
    )


elements = st.lists(
    st.tuples(
        st.integers(0, 2),
        st.lists(st.tuples(st.floats(-60, 60), st.floats(-60, 60)), min_size=2, max_size=8),
    ),
    min_size=1,
    max_size=25,
)


@settings(max_examples=60, deadline=None)
@given(
    elements=elements,
    steps=st.lists(st.tuples(st.floats(0.0, 8.0), st.floats(-0.6, 0.6)), min_size=1, max_size=25),
    seed=st.integers(0, 10_000),
    repeat=st.booleans(),
)
def test_the_ids_are_those_of_the_old_algorithm(
    elements: list[tuple[int, list[tuple[float, float]]]],
    steps: list[tuple[float, float]],
    seed: int,
    repeat: bool,
) -> None:
    rng = np.random.default_rng(seed)
    world = [(c, shapely.LineString(points)) for c, points in elements if len(set(points)) > 1]
    x, y, yaw = -40.0, 0.0, 0.0
    samples = []
    for distance, turn in [(0.0, 0.0), *steps]:
        yaw += turn
        x, y = x + distance * math.cos(yaw), y + distance * math.sin(yaw)
        window = shapely.box(x - WINDOW_M, y - WINDOW_M / 2, x + WINDOW_M, y + WINDOW_M / 2)
        lines, classes = [], []
        for class_id, line in world:
            piece = shapely.intersection(line, window)
            for part in shapely.get_parts(shapely.line_merge(piece)):
                if isinstance(part, shapely.LineString) and part.length > 0:
                    lines.append(np.asarray(part.coords))
                    classes.append(class_id)
        if repeat and lines:
            lines.append(lines[0])
            classes.append(classes[0])
        order = rng.permutation(len(lines))
        ego = pose(x, y, yaw)
        samples.append(sample(ego, [lines[k] for k in order], [classes[k] for k in order]))
    world_lines = planar_world_lines("ego")
    new = [ids.tolist() for ids in scene_track_ids(samples, world_lines)]
    old = [ids.tolist() for ids in reference_scene_track_ids(samples, lines_of(world_lines))]
    assert new == old


@settings(max_examples=40, deadline=None)
@given(
    lines=st.lists(
        st.lists(
            st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-3, 3)),
            min_size=2,
            max_size=6,
        ),
        max_size=6,
    ),
    ego=st.tuples(
        st.floats(-1e4, 1e4),
        st.floats(-1e4, 1e4),
        st.floats(-math.pi, math.pi),
        st.floats(-50, 50),
        st.floats(-0.1, 0.1),
    ),
)
def test_av2_world_lines_are_the_floats_of_line_by_line(
    lines: list[list[tuple[float, float, float]]],
    ego: tuple[float, float, float, float, float],
) -> None:
    polylines = [np.asarray(line, np.float32) for line in lines]
    record = sample(pose(*ego), [np.zeros((2, 2))] * len(lines), [0] * len(lines))
    record = replace(record, instance_polyline=polylines)
    new, old = se3_world_lines(record), reference_se3_world_lines(record)
    expected = np.concatenate(old) if old else np.zeros((0, 2))
    assert new.dtype == expected.dtype and np.array_equal(new, expected)


@settings(max_examples=100, deadline=None)
@given(sizes=st.lists(st.integers(1, 300), min_size=1, max_size=30), seed=st.integers(0, 10_000))
def test_kept_lengths_are_the_sums_line_by_line(sizes: list[int], seed: int) -> None:
    """Lines of many segments too (numpy sums 8 or more pairwise, so an add.reduceat over the
    scene would differ in the last bits): the floats of the old algorithm's sum per line."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(sum(sizes), 2)) * rng.uniform(0.01, 100) + rng.uniform(-1e4, 1e4, 2)
    lines = np.split(points, np.cumsum(sizes)[:-1])
    expected = [float(np.hypot(*np.diff(line, axis=0).T).sum()) for line in lines]
    assert _kept_lengths(points, np.array(sizes, np.int64)).tolist() == expected
