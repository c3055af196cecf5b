"""The AV2 converter on the four real sensor logs of the fixtures (poses mode, 10 Hz).

Writes one top-down PNG per log for a person to look at: into $MAPDATA_AV2_RENDER_DIR when set,
else into pytest's temporary folder (the path is printed with `-s`).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree

from mapdata.converters.av2 import Av2Converter
from mapdata.converters.av2.frames import read_poses
from mapdata.converters.av2.gt import _patches, ego_from_city, log_instances
from mapdata.converters.av2.index import LogIndex
from mapdata.converters.av2.log_map import load_log_map
from mapdata.geometry import Frame, polygon_outlines, roi_box
from mapdata.geometry_batch import transform_points_se3
from mapdata.types import GTConfig, MapClass, MapSample
from tests.reference.av2 import reference_instances

pytestmark = pytest.mark.fixtures
CONFIG = GTConfig()
INNER = 0.2  # outlines are cut by the ROI box shrunk by 0.2 m
# BGR: dividers orange, crossings red, boundaries green.
COLOURS = {
    MapClass.DIVIDER: (0, 165, 255),
    MapClass.PED_CROSSING: (60, 60, 255),
    MapClass.BOUNDARY: (80, 255, 80),
}


@pytest.fixture(scope="module")
def converted(av2_sensor_val: Path) -> dict[str, list[MapSample]]:
    converter = Av2Converter(av2_sensor_val, "val", CONFIG, frames="poses", hz=10.0)
    tasks = converter.list_tasks().tasks
    assert len(tasks) == 4
    return {task.scene_id: converter.convert_task(task, frozenset()) for task in tasks}


def test_every_frame_gets_gt(av2_sensor_val: Path, converted: dict[str, list]) -> None:
    for log_id, results in converted.items():
        stamps = read_poses(av2_sensor_val / log_id).timestamps_ns
        ticks = (int(stamps[-1]) - int(stamps[0])) // 100_000_000 + 1
        assert len(results) == ticks, log_id
        assert all(isinstance(r, MapSample) and r.num_instances > 0 for r in results), log_id
        times = [r.timestamp_ns for r in results]
        assert times == sorted(times) and len(set(times)) == len(times)


def test_every_log_has_dividers_and_boundaries(converted: dict[str, list]) -> None:
    for log_id, samples in converted.items():
        classes = np.concatenate([s.instance_class for s in samples])
        for cls in (MapClass.DIVIDER, MapClass.BOUNDARY):
            assert (classes == cls).sum() > 0, (log_id, cls)
        # Most frames see both (on these logs at least 89 %: some frames stand in intersections).
        both = [
            {MapClass.DIVIDER, MapClass.BOUNDARY} <= set(s.instance_class.tolist()) for s in samples
        ]
        assert np.mean(both) > 0.8, log_id


def test_every_point_is_inside_the_roi(converted: dict[str, list]) -> None:
    x0, y0, x1, y1 = CONFIG.roi
    for samples in converted.values():
        for s in samples:
            pts = s.instance_points.reshape(-1, 3)
            assert (pts[:, 0] >= x0).all() and (pts[:, 0] <= x1).all()
            assert (pts[:, 1] >= y0).all() and (pts[:, 1] <= y1).all()
            for cls, line in zip(s.instance_class, s.instance_polyline, strict=True):
                if cls != MapClass.DIVIDER:  # outlines are cut by the shrunk box
                    assert (np.abs(line[:, 0]) <= x1 - INNER + 1e-3).all()
                    assert (np.abs(line[:, 1]) <= y1 - INNER + 1e-3).all()


def on_inner_border(point: np.ndarray) -> bool:
    x0, y0, x1, y1 = CONFIG.roi
    return bool(
        min(abs(point[0] - (x0 + INNER)), abs(point[0] - (x1 - INNER)),
            abs(point[1] - (y0 + INNER)), abs(point[1] - (y1 - INNER))) < 1e-4
    )  # fmt: skip


def test_rings_are_closed_exactly_where_gt_spec_says(converted: dict[str, list]) -> None:
    closed_seen = open_outline_seen = 0
    for samples in converted.values():
        for s in samples:
            for cls, closed, line in zip(
                s.instance_class, s.instance_closed, s.instance_polyline, strict=True
            ):
                assert closed == (len(line) > 2 and np.array_equal(line[0], line[-1]))
                if cls == MapClass.DIVIDER:
                    assert not closed  # a root-to-leaf path never returns to its root
                elif closed:  # an outline that was never cut: wholly inside the box
                    closed_seen += 1
                    x0, y0, x1, y1 = CONFIG.roi
                    assert (line[:, 0] > x0 + INNER - 1e-4).all()
                    assert (line[:, 0] < x1 - INNER + 1e-4).all()
                    assert (line[:, 1] > y0 + INNER - 1e-4).all()
                    assert (line[:, 1] < y1 - INNER + 1e-4).all()
                else:  # cut by the shrunk box: both ends lie on its border
                    open_outline_seen += 1
                    assert on_inner_border(line[0]) and on_inner_border(line[-1])
    assert closed_seen > 0 and open_outline_seen > 0


def render(sample: MapSample, path: Path, scale: int = 4) -> None:
    """Top-down view (vehicle heading up): mask channels dimmed, polylines bright."""
    _, height, width = sample.mask.shape
    image = np.zeros((height * scale, width * scale, 3), np.uint8)
    for cls, colour in COLOURS.items():
        layer = cv2.resize(sample.mask[cls], (width * scale, height * scale), cv2.INTER_NEAREST)
        image[layer > 0] = np.array(colour) // 3
    _, _, x1, y1 = CONFIG.roi
    px = scale / CONFIG.resolution
    for cls, line in zip(sample.instance_class, sample.instance_polyline, strict=True):
        cols, rows = (y1 - line[:, 1]) * px, (x1 - line[:, 0]) * px
        pts = np.round(np.stack([cols, rows], axis=1) * 16).astype(np.int32)
        cv2.polylines(image, [pts], False, COLOURS[MapClass(cls)], 2, cv2.LINE_AA, shift=4)
    centre = (int(y1 * px), int(x1 * px))
    cv2.circle(image, centre, 6, (255, 255, 255), -1)
    cv2.putText(image, sample.sample_id[:8], (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                (255, 255, 255), 1)  # fmt: skip
    assert cv2.imwrite(str(path), image)


def test_one_rendered_png_per_log(converted: dict[str, list], tmp_path_factory) -> None:
    out = Path(os.environ.get("MAPDATA_AV2_RENDER_DIR") or tmp_path_factory.mktemp("av2_png"))
    out.mkdir(parents=True, exist_ok=True)
    for log_id, samples in converted.items():
        busiest = max(samples, key=lambda s: (len(set(s.instance_class.tolist())), s.num_instances))
        path = out / f"{log_id}.png"
        render(busiest, path)
        image = cv2.imread(str(path))
        assert image is not None and image.shape[:2] == (800, 400)
        assert (image.reshape(-1, 3) > 0).any(axis=1).mean() > 0.01  # something was drawn
    print(f"AV2 renders in {out}")


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (xy) between two polylines, densified to 0.1 m."""
    da, db = (
        shapely.get_coordinates(shapely.segmentize(shapely.LineString(line[:, :2]), 0.1))
        for line in (a, b)
    )
    return 0.5 * (cKDTree(db).query(da)[0].mean() + cKDTree(da).query(db)[0].mean())


@pytest.mark.slow
def test_fast_path_matches_the_literal_reference_on_real_frames(
    av2_sensor_val: Path, converted: dict[str, list]
) -> None:
    checked = identical = 0
    for log_id, samples in converted.items():
        log_map, poses = load_log_map(av2_sensor_val / log_id), read_poses(av2_sensor_val / log_id)
        by_time = {int(t): i for i, t in enumerate(poses.timestamps_ns)}
        for sample in samples[::3]:
            reference = reference_instances(
                log_map, poses.matrices[by_time[sample.timestamp_ns]], CONFIG.roi
            )
            ref_classes = [c for c, _ in reference]
            for cls in MapClass:
                assert (sample.instance_class == cls).sum() == ref_classes.count(cls)
            assert sample.instance_class.tolist() == ref_classes  # same order
            for ours, (_, theirs) in zip(sample.instance_polyline, reference, strict=True):
                if np.array_equal(ours, theirs.astype(np.float32)):  # the usual case: Chamfer 0
                    identical += 1
                else:
                    assert chamfer(ours, theirs) < 0.01
            checked += 1
    assert checked >= 200 and identical > 0


def test_batched_frames_equal_single_frames_and_the_core_outlines(av2_sensor_val: Path) -> None:
    """A frame's GT does not depend on its batch; boundary outlines equal the core's."""
    log_dir = av2_sensor_val / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
    log_map, poses = load_log_map(log_dir), read_poses(log_dir)
    frames = poses.matrices[::150]  # every 0.75 s
    index = LogIndex(log_map)
    batched = log_instances(index, frames, CONFIG)
    inner = roi_box(CONFIG.roi, -INNER)
    for pose, together in zip(frames, batched, strict=True):
        alone = log_instances(LogIndex(log_map), pose[None], CONFIG)[0]
        assert [i.class_id for i in alone] == [i.class_id for i in together]
        for a, b in zip(alone, together, strict=True):
            assert np.array_equal(a.polyline, b.polyline) and a.closed == b.closed
        # The core's polygon_outlines over the same union gives the same boundary lines.
        patch = Frame.from_pose(pose).patch(CONFIG.roi)
        near = [p for p in log_map.drivable_areas if shapely.Polygon(p.xyz).intersects(patch)]
        pieces = [shapely.Polygon(p.xyz).intersection(patch) for p in near]
        to_ego = functools.partial(transform_points_se3, matrix=ego_from_city(pose))
        moved = [shapely.transform(g, to_ego, include_z=True) for g in pieces]
        core = polygon_outlines(shapely.union_all(moved), inner, exterior_cw=True)
        ours = [i.polyline for i in together if i.class_id == MapClass.BOUNDARY]
        assert len(core) == len(ours)
        for c, o in zip(core, ours, strict=True):
            assert np.allclose(c, o, atol=1e-9)


def test_batched_patches_are_the_core_patches(av2_sensor_val: Path) -> None:
    poses = read_poses(av2_sensor_val / "3b3570b4-7b0b-3268-a571-b0889dbf40b6").matrices[::40]
    ours = _patches(poses, CONFIG.roi)
    core = [Frame.from_pose(pose, origin="ego").patch(CONFIG.roi) for pose in poses]
    assert all(shapely.equals_exact(a, b, tolerance=0) for a, b in zip(ours, core, strict=True))


def test_chamfer_of_two_parallel_lines_is_their_distance() -> None:
    a = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    assert chamfer(a, a + [0.0, 0.02, 5.0]) == pytest.approx(0.02)  # xy only
    assert chamfer(a, a[::-1]) == pytest.approx(0.0, abs=1e-12)  # order does not matter
