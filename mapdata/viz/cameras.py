"""`render_cameras`: one sample's GT (and predictions) drawn into every camera image, the
cameras in their natural arrangement beside the top-down picture, one legend (the top-down
picture's).

Lines are projected with the reader's ego2img; each segment is clipped exactly at the near
plane (depth `NEAR_M` in the camera) before the perspective divide, and OpenCV clips what is
left at the image edge. 2D GT (nuScenes) and predictions lie on the ground (`ground_z`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mapdata.types import GTConfig, MapClass, MapSample
from mapdata.viz import draw
from mapdata.viz.camera_views import CameraView, SampleViews
from mapdata.viz.layout import MARGIN
from mapdata.viz.palette import BACKGROUND, GT_COLOURS, INK, PRED_COLOURS
from mapdata.viz.render import Predictions, render_sample

NEAR_M = 0.5  # metres in front of the camera where lines are cut
BLANK = (236, 236, 236)  # a camera without its image
HORIZON = (170, 170, 170)  # drawn on a blank canvas, to show where the camera looks
HORIZON_M = 10_000.0  # the ground this far away stands for the horizon
GAP = 6  # px between camera tiles
LABEL_FONT = 0.45
GT_WIDTH = 2
PRED_WIDTH = 2
# Rows of the picture, left to right as a viewer of each row sees the cameras.
ARRANGEMENTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "nuscenes": (
        ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"),
        ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"),
    ),
    "av2": (
        (
            "ring_side_left",
            "ring_front_left",
            "ring_front_center",
            "ring_front_right",
            "ring_side_right",
        ),
        ("ring_rear_left", "ring_rear_right"),
    ),
}


def image_runs(points: np.ndarray, ego2img: np.ndarray, near: float = NEAR_M) -> list[np.ndarray]:
    """The parts of a GT-frame polyline [K, 3] in front of the camera's near plane, as pixel
    polylines [M, 2]: each segment crossing the plane is cut where it crosses (homogeneous
    image coordinates are linear along a 3D segment, so the cut is exact)."""
    homogeneous = np.c_[np.asarray(points, np.float64), np.ones(len(points))] @ ego2img.T
    depth = homogeneous[:, 2]
    front = depth >= near
    runs: list[np.ndarray] = []
    current: list[np.ndarray] = []

    def cut(a: int, b: int) -> np.ndarray:
        t = (depth[a] - near) / (depth[a] - depth[b])
        return homogeneous[a] + t * (homogeneous[b] - homogeneous[a])

    for i in range(len(points)):
        if front[i]:
            if not current and i > 0:  # entering: start at the plane
                current.append(cut(i, i - 1))
            current.append(homogeneous[i])
        elif current:  # leaving: end at the plane
            current.append(cut(i - 1, i))
            runs.append(np.array(current))
            current = []
    if current:
        runs.append(np.array(current))
    return [run[:, :2] / run[:, 2:3] for run in runs if len(run) >= 2]


def _horizon(ground_z: float) -> np.ndarray:
    """A ring of ground points `HORIZON_M` away all around (their image is the horizon)."""
    angles = np.linspace(-np.pi, np.pi, 721)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1) * HORIZON_M
    ring[:, 2] = ground_z
    return ring


def _on_ground(polyline: np.ndarray, ground_z: float, flat: bool) -> np.ndarray:
    line = np.asarray(polyline, np.float64)
    points = np.zeros((len(line), 3))
    points[:, : min(3, line.shape[1])] = line[:, :3]
    if flat or line.shape[1] < 3:
        points[:, 2] = ground_z
    return points


def draw_view(
    view: CameraView,
    sample: MapSample,
    ground_z: float,
    predictions: Predictions | None,
) -> np.ndarray:
    """The camera's image (or a blank canvas) with the GT and predictions drawn on it."""
    width, height = view.size
    if view.image is None:
        tile = np.full((height, width, 3), BLANK, np.uint8)
        for run in image_runs(_horizon(ground_z), view.ego2img):
            draw.polyline(tile, _bounded(run), HORIZON, 1)
    else:
        tile = np.ascontiguousarray(view.image)
    flat = not any(np.asarray(p)[:, 2].any() for p in sample.instance_polyline if len(p))
    for class_id, polyline in zip(sample.instance_class, sample.instance_polyline, strict=True):
        colour = GT_COLOURS[MapClass(int(class_id))]
        for run in image_runs(_on_ground(polyline, ground_z, flat), view.ego2img):
            draw.polyline(tile, _bounded(run), colour, GT_WIDTH)
    if predictions is not None:
        for class_id, _, polyline in zip(*predictions, strict=True):
            colour = PRED_COLOURS[MapClass(int(class_id))]
            for run in image_runs(_on_ground(polyline, ground_z, True), view.ego2img):
                draw.dashed_polyline(tile, _bounded(run), colour, PRED_WIDTH, 9.0, 6.0)
    label = view.name if not view.note else f"{view.name}: {view.note}"
    draw.text(tile, label, (6, 16), INK if view.image is None else (255, 255, 255), LABEL_FONT)
    return tile


def _bounded(pixels: np.ndarray) -> np.ndarray:
    """Pixels clamped far outside any image, so OpenCV's fixed point cannot overflow (a point
    just past the near plane can project millions of px away; the clamp keeps its direction
    to within a tiny angle and OpenCV clips the line at the image edge)."""
    return np.clip(pixels, -1.0e5, 1.0e5)


def arrange(dataset: str, names: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """The rows of cameras of a picture: the dataset's arrangement, else one row as given."""
    rows = ARRANGEMENTS.get(dataset)
    if rows is None or sorted(n for row in rows for n in row) != sorted(names):
        return (tuple(names),)
    return rows


def _camera_grid(tiles: dict[str, np.ndarray], rows: tuple[tuple[str, ...], ...]) -> np.ndarray:
    """Rows of tiles, each row centred, tiles of a row bottom-aligned on its tallest."""
    row_images = []
    for row in rows:
        height = max(tiles[n].shape[0] for n in row)
        width = sum(tiles[n].shape[1] for n in row) + GAP * (len(row) - 1)
        image = np.full((height, width, 3), BACKGROUND, np.uint8)
        x = 0
        for name in row:
            tile = tiles[name]
            top = (height - tile.shape[0]) // 2
            image[top : top + tile.shape[0], x : x + tile.shape[1]] = tile
            x += tile.shape[1] + GAP
        row_images.append(image)
    width = max(r.shape[1] for r in row_images)
    height = sum(r.shape[0] for r in row_images) + GAP * (len(row_images) - 1)
    grid = np.full((height, width, 3), BACKGROUND, np.uint8)
    y = 0
    for row_image in row_images:
        left = (width - row_image.shape[1]) // 2
        grid[y : y + row_image.shape[0], left : left + row_image.shape[1]] = row_image
        y += row_image.shape[0] + GAP
    return grid


def render_cameras(
    sample: MapSample,
    config: GTConfig,
    views: SampleViews,
    *,
    predictions: Predictions | None = None,
    score_threshold: float = 0.4,
    bev_scale: int = 3,
    show_mask: bool = True,
) -> np.ndarray:
    """RGB uint8 picture: the camera grid on the left, the top-down picture (with its header
    and the one legend) on the right; predictions below `score_threshold` left out."""
    bev = render_sample(
        sample,
        config,
        predictions=predictions,
        scale=bev_scale,
        score_threshold=score_threshold,
        show_mask=show_mask,
    )
    shown = None
    if predictions is not None:
        classes, scores, lines = predictions
        keep = np.flatnonzero(np.asarray(scores, np.float64) >= score_threshold).tolist()
        shown = (np.asarray(classes)[keep], np.asarray(scores)[keep], [lines[i] for i in keep])
    tiles = {v.name: draw_view(v, sample, views.ground_z, shown) for v in views.views}
    grid = _camera_grid(tiles, arrange(sample.dataset, [v.name for v in views.views]))
    height = max(grid.shape[0] + 2 * MARGIN, bev.shape[0])
    picture = np.full(
        (height, MARGIN + grid.shape[1] + MARGIN + bev.shape[1], 3), BACKGROUND, np.uint8
    )
    top = (height - grid.shape[0]) // 2
    picture[top : top + grid.shape[0], MARGIN : MARGIN + grid.shape[1]] = grid
    picture[: bev.shape[0], MARGIN + grid.shape[1] + MARGIN :] = bev
    return picture
