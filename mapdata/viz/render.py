"""`render_sample`: a top-down picture of one cached sample's GT, optionally with predictions.

Vehicle heading up, as the masks: x forward is up, y left is left. Drawn with OpenCV
(anti-aliased, sub-pixel, deterministic: the same sample and options give the same pixels).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import shapely

from mapdata.geometry import line_parts, roi_box
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapClass, MapSample
from mapdata.viz import draw
from mapdata.viz.layout import (
    FONT,
    MARGIN,
    ROW_HEIGHT,
    Layout,
    fitting_font_scale,
    image_width,
    make_layout,
)
from mapdata.viz.legend import draw_legend, flow
from mapdata.viz.palette import (
    BACKGROUND,
    EGO,
    GRID,
    GT_COLOURS,
    INK,
    MASK_ALPHA,
    MERGED_MASK_COLOUR,
    PRED_COLOURS,
    ROI_FRAME,
)

# Predictions in the evaluator's in-memory form: class ids [M], scores [M], M polylines [L, ≥2]
# in the GT frame, metres.
Predictions = tuple[np.ndarray, np.ndarray, Sequence[np.ndarray]]

DEFAULT_SCALE = 5  # image px per raster pixel: 6 cm per image px at 0.3 m resolution
DEFAULT_SCORE_THRESHOLD = 0.4
ARROW_SPACING_M = 12.0  # one direction arrow per this many metres of line
GRID_STEP_M = 10.0
HEADER_FONT = 0.45
PNG_COMPRESSION = 6  # zlib level: half the size of OpenCV's default for +10 ms
SCORE_FONT = 0.35
AXIS_FONT = 0.35
LABEL_PAD = 2  # px kept free around every score label


def render_sample(
    sample: MapSample,
    config: GTConfig,
    *,
    predictions: Predictions | None = None,
    scale: int = DEFAULT_SCALE,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    show_mask: bool = True,
    show_points: bool = True,
    show_gt: bool = True,
    axes: bool = False,
) -> np.ndarray:
    """RGB uint8 [height, width, 3] picture of `sample` (made with `config`).

    Polylines in their class colour with direction arrows, a filled start disc and a hollow end
    circle (a closed ring has only the start: it ends where it starts); the fixed-number points
    as dots; the BEV mask as a translucent tint per class; the ROI frame, a 10 m grid, the ego
    at the frame origin; predictions with score ≥ `score_threshold` dashed in a darker shade,
    labelled with their score where the label has room (labels never overlap: higher scores are
    placed first, a label with no free place is left out). Header: sample id, metadata, counts
    per class of `config`; legend below the map (the config's classes, plus any other class a
    shown prediction has). `show_gt=False` leaves out the GT lines (the predictions' panel of a
    side-by-side picture); `axes` adds metre tick labels (x forward on the left, y left below).
    """
    _check_sample(sample, config)
    shown = _shown_predictions(predictions, score_threshold, sample.sample_id)
    classes = _legend_classes(config, shown)
    layout = make_layout(config, scale, len(flow(image_width(config, scale), classes)), axes=axes)
    image = np.full((layout.height, layout.width, 3), BACKGROUND, dtype=np.uint8)
    _draw_grid(image, layout)
    mask = sample.mask if show_mask else None
    if mask is not None:
        _tint_mask(image, layout, mask)
    _draw_frame(image, layout)
    if axes:
        _draw_axes(image, layout)
    _draw_ego(image, layout)
    if show_gt:
        _draw_instances(image, layout, sample, show_points)
    if shown is not None:
        _draw_predictions(image, layout, shown)
    _draw_header(
        image,
        layout,
        _header_lines(
            sample, config, mask is not None, predictions, shown, score_threshold, show_gt
        ),
    )
    draw_legend(image, layout, classes)
    return image


def _legend_classes(config: GTConfig, shown: Predictions | None) -> tuple[str, ...]:
    """The config's class names, and those only shown predictions have, in id order."""
    predicted = set() if shown is None else {int(c) for c in np.asarray(shown[0]).tolist()}
    return tuple(
        name
        for class_id, name in enumerate(ALL_CLASS_NAMES)
        if name in config.classes or class_id in predicted
    )


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB picture as PNG (creating the folder); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    bgr = np.ascontiguousarray(image[..., ::-1])
    if not cv2.imwrite(str(out), bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]):
        raise OSError(f"{out}: could not write the PNG")
    return out


def line_thickness(scale: int) -> int:
    """GT line width in px; predictions are one px thinner."""
    return max(2, (scale + 1) // 2)


def _check_sample(sample: MapSample, config: GTConfig) -> None:
    count = len(sample.instance_class)
    if len(sample.instance_polyline) != count or len(sample.instance_closed) != count:
        raise ValueError(
            f"sample {sample.sample_id}: {count} classes, {len(sample.instance_polyline)} "
            f"polylines and {len(sample.instance_closed)} closed flags do not match"
        )
    known = [ALL_CLASS_NAMES.index(name) for name in config.classes]
    bad = [int(c) for c in sample.instance_class if int(c) not in known]
    if bad:
        raise ValueError(
            f"sample {sample.sample_id}: class id {bad[0]} is not one of the config's classes "
            f"{config.classes}"
        )
    if sample.mask is not None and tuple(sample.mask.shape) != config.raster_shape:
        raise ValueError(
            f"sample {sample.sample_id}: mask shape {tuple(sample.mask.shape)} is not the "
            f"config's raster shape {config.raster_shape}"
        )


def _shown_predictions(
    predictions: Predictions | None, threshold: float, sample_id: str
) -> Predictions | None:
    """The predictions at or above the threshold, lowest score first (drawn below higher)."""
    if predictions is None:
        return None
    classes, scores, polylines = predictions
    classes, scores = np.asarray(classes), np.asarray(scores, dtype=np.float64)
    if not len(classes) == len(scores) == len(polylines):
        raise ValueError(
            f"predictions for {sample_id}: {len(classes)} classes, {len(scores)} scores and "
            f"{len(polylines)} polylines do not match"
        )
    for index, (class_id, line) in enumerate(zip(classes.tolist(), polylines, strict=True)):
        coords = np.asarray(line)
        if not 0 <= int(class_id) < len(ALL_CLASS_NAMES):
            raise ValueError(f"predictions for {sample_id}: #{index} has class id {class_id}")
        if coords.ndim != 2 or coords.shape[1] < 2 or len(coords) < 2:
            raise ValueError(
                f"predictions for {sample_id}: #{index} needs a polyline [L >= 2, 2], "
                f"got shape {coords.shape}"
            )
        if not np.isfinite(coords[:, :2]).all() or not np.isfinite(scores[index]):
            raise ValueError(f"predictions for {sample_id}: #{index} is not finite")
    keep = np.flatnonzero(scores >= threshold)
    keep = keep[np.argsort(scores[keep], kind="stable")]
    return classes[keep], scores[keep], [np.asarray(polylines[i]) for i in keep.tolist()]


def _draw_grid(image: np.ndarray, layout: Layout) -> None:
    """Light lines every 10 m through the frame origin, clipped to the map area."""
    x_min, y_min, x_max, y_max = layout.roi
    rows, cols = layout.map_slice
    area = image[rows, cols]
    for x in np.arange(np.ceil(x_min / GRID_STEP_M), np.floor(x_max / GRID_STEP_M) + 1):
        v = round((x_max - x * GRID_STEP_M) * layout.px_per_metre)
        if 0 <= v < layout.map_height:
            area[v, :] = GRID
    for y in np.arange(np.ceil(y_min / GRID_STEP_M), np.floor(y_max / GRID_STEP_M) + 1):
        u = round((y_max - y * GRID_STEP_M) * layout.px_per_metre)
        if 0 <= u < layout.map_width:
            area[:, u] = GRID


def _tint_mask(image: np.ndarray, layout: Layout, mask: np.ndarray) -> None:
    """Blend each mask channel's pixels towards its class colour (one grey for a merged mask),
    channel after channel; raster pixel (r, c) covers a scale × scale block of the map area.
    Only lit pixels are touched."""
    rows, cols = layout.map_slice
    area = image[rows, cols]
    lit = np.repeat(np.repeat(mask.any(axis=0), layout.scale, 0), layout.scale, 1)
    v, u = np.nonzero(lit)
    channels = mask[:, v // layout.scale, u // layout.scale] > 0
    values = area[v, u].astype(np.float64)
    if len(mask) == 1:
        colours = [MERGED_MASK_COLOUR]
    else:
        colours = [GT_COLOURS[MapClass(c)] for c in range(len(mask))]
    for on, colour in zip(channels, colours, strict=True):
        values[on] = values[on] * (1.0 - MASK_ALPHA) + np.asarray(colour, np.float64) * MASK_ALPHA
    area[v, u] = np.rint(values).astype(np.uint8)


def _draw_frame(image: np.ndarray, layout: Layout) -> None:
    """A 1-px rectangle just outside the map area: the ROI's border."""
    top, left = layout.map_top - 1, layout.map_left - 1
    bottom, right = layout.map_top + layout.map_height, layout.map_left + layout.map_width
    cv2.rectangle(image, (left, top), (right, bottom), ROI_FRAME, 1, cv2.LINE_8)


def _draw_ego(image: np.ndarray, layout: Layout) -> None:
    """A triangle at the frame origin pointing forward (up), 4 m long and 2 m wide."""
    outline = np.array([[2.5, 0.0], [-1.5, 1.0], [-1.5, -1.0]])
    draw.fill(image, layout.to_image(outline)[None], EGO)


def _draw_instances(
    image: np.ndarray, layout: Layout, sample: MapSample, show_points: bool
) -> None:
    """Lines first, then arrows, points and end markers on top of every line."""
    thickness = line_thickness(layout.scale)
    radius = max(3.0, 0.9 * layout.scale)
    lines = [layout.to_image(np.asarray(p)[:, :2]) for p in sample.instance_polyline]
    colours = [GT_COLOURS[MapClass(int(c))] for c in sample.instance_class]
    for pixels, colour in zip(lines, colours, strict=True):
        draw.polyline(image, pixels, colour, thickness)
    spacing = ARROW_SPACING_M * layout.px_per_metre
    for pixels, colour in zip(lines, colours, strict=True):
        draw.direction_arrows(image, pixels, colour, max(4.0, 1.8 * layout.scale), spacing)
    points = np.asarray(sample.instance_points)
    if show_points and len(points) == len(lines):
        for resampled in points:
            draw.dots(image, layout.to_image(resampled[:, :2]), max(1.0, 0.3 * layout.scale), INK)
    closed = np.asarray(sample.instance_closed, dtype=bool).tolist()
    for pixels, colour, is_ring in zip(lines, colours, closed, strict=True):
        if not is_ring:
            draw.ring(image, pixels[-1], radius, colour, BACKGROUND)
        draw.disc(image, pixels[0], radius, colour, INK)


def _draw_axes(image: np.ndarray, layout: Layout) -> None:
    """Tick marks and metre labels at the grid lines: x (forward) left of the map, y (left)
    below it, and the axis names."""
    x_min, y_min, x_max, y_max = layout.roi
    left = layout.map_left - 1
    bottom = layout.map_top + layout.map_height
    for x in _grid_values(x_min, x_max):
        v = layout.map_top + round((x_max - x) * layout.px_per_metre)
        image[v, left - 4 : left] = INK
        label = f"{x:g}"
        draw.text(image, label, (left - 6 - text_size(label)[0], v + 4), INK, AXIS_FONT)
    for y in _grid_values(y_min, y_max):
        u = layout.map_left + round((y_max - y) * layout.px_per_metre)
        image[bottom : bottom + 4, u] = INK
        label = f"{y:g}"
        draw.text(image, label, (u - text_size(label)[0] // 2, bottom + 15), INK, AXIS_FONT)
    names = "metres: x forward (left axis), y left (bottom axis)"
    middle = layout.map_left + layout.map_width // 2
    draw.text(image, names, (middle - text_size(names)[0] // 2, bottom + 27), INK, AXIS_FONT)


def _grid_values(low: float, high: float) -> list[float]:
    """The multiples of GRID_STEP_M in [low, high]."""
    first, last = np.ceil(low / GRID_STEP_M), np.floor(high / GRID_STEP_M)
    return [float(k * GRID_STEP_M) for k in np.arange(first, last + 1)]


def text_size(message: str, font_scale: float = AXIS_FONT) -> tuple[int, int]:
    """(width, height above the baseline) of `message` in px."""
    (width, height), _ = cv2.getTextSize(message, FONT, font_scale, 1)
    return int(width), int(height)


def _draw_predictions(image: np.ndarray, layout: Layout, shown: Predictions) -> None:
    """Dashed lines with a start disc, lowest score first; then the score labels."""
    thickness = max(1, line_thickness(layout.scale) - 1)
    labels: list[tuple[float, np.ndarray, tuple[int, int, int]]] = []
    for class_id, score, line in zip(*shown, strict=True):
        colour = PRED_COLOURS[MapClass(int(class_id))]
        parts = [
            layout.to_image(part)
            for part in visible_parts(np.asarray(line, dtype=np.float64)[:, :2], layout.roi)
        ]
        for pixels in parts:
            draw.dashed_polyline(
                image, pixels, colour, thickness, 3.0 * layout.scale, 2.0 * layout.scale
            )
        if parts:  # start marker at the first visible vertex
            draw.disc(image, parts[0][0], max(2.0, 0.5 * layout.scale), colour, colour)
            labels.append((float(score), parts[0], colour))
    _draw_score_labels(image, layout, labels)


def _draw_score_labels(
    image: np.ndarray, layout: Layout, labels: list[tuple[float, np.ndarray, tuple[int, int, int]]]
) -> None:
    """Each placed score on a background box, in its prediction's colour."""
    placed = place_score_labels(layout, [(score, pixels) for score, pixels, _ in labels])
    for (message, origin, box), (_, _, colour) in zip(placed, labels, strict=True):
        if box is None:
            continue
        image[box[1] : box[3] + 1, box[0] : box[2] + 1] = BACKGROUND
        draw.text(image, message, origin, colour, SCORE_FONT)


Box = tuple[int, int, int, int]  # left, top, right, bottom image px, inclusive


def place_score_labels(
    layout: Layout, labels: list[tuple[float, np.ndarray]]
) -> list[tuple[str, tuple[int, int], Box | None]]:
    """Where each (score, line pixels) label goes: beside its line (at the start, then a quarter,
    half, three quarters along it), highest score first, at the first place inside the map area
    that overlaps no label already placed. A label with no such place gets box None and is left
    out, so no two labels ever overlap. Returned in the input order: (text, origin, box)."""
    placed: list[Box] = []
    result: list[tuple[str, tuple[int, int], Box | None]] = [("", (0, 0), None)] * len(labels)
    rows, cols = layout.map_slice
    order = sorted(range(len(labels)), key=lambda i: -labels[i][0])
    for index in order:
        score, pixels = labels[index]
        message = f"{score:.2f}"
        width, height = text_size(message, SCORE_FONT)
        result[index] = (message, (0, 0), None)
        lengths = draw.arc_lengths(pixels)
        anchors, _ = draw.points_along(pixels, lengths[-1] * np.array([0.0, 0.25, 0.5, 0.75]))
        offsets = ((5, -5), (5, height + 5), (-width - 5, -5), (-width - 5, height + 5))
        candidates = [
            (u + du, v + dv) for u, v in np.rint(anchors).astype(int).tolist() for du, dv in offsets
        ]
        for u, v in candidates:
            box = (u - 1, v - height - 1, u + width + 1, v + 3)
            inside = cols.start <= box[0] and box[2] < cols.stop
            inside = inside and rows.start <= box[1] and box[3] < rows.stop
            if inside and not any(_overlap(box, other) for other in placed):
                placed.append(box)
                result[index] = (message, (u, v), box)
                break
    return result


def _overlap(a: Box, b: Box) -> bool:
    """Whether two (left, top, right, bottom) boxes, each grown by LABEL_PAD, overlap."""
    return not (
        a[2] + LABEL_PAD < b[0] - LABEL_PAD
        or b[2] + LABEL_PAD < a[0] - LABEL_PAD
        or a[3] + LABEL_PAD < b[1] - LABEL_PAD
        or b[3] + LABEL_PAD < a[1] - LABEL_PAD
    )


def visible_parts(polyline: np.ndarray, roi: tuple[float, float, float, float]) -> list[np.ndarray]:
    """The parts of a [L, 2] polyline (metres) inside the ROI grown by its own size on every
    side, in order: a wild prediction of an untrained model is drawn like a sane one, exactly
    where it crosses the picture, and costs no more."""
    x_min, y_min, x_max, y_max = roi
    view = roi_box(roi, margin=max(x_max - x_min, y_max - y_min))
    if shapely.contains(view, shapely.multipoints(polyline)):
        return [polyline]
    return line_parts(shapely.intersection(shapely.LineString(polyline), view))


def _header_lines(
    sample: MapSample,
    config: GTConfig,
    mask_drawn: bool,
    predictions: Predictions | None,
    shown: Predictions | None,
    threshold: float,
    show_gt: bool = True,
) -> list[str]:
    counts = np.bincount(
        np.asarray(sample.instance_class, dtype=np.int64), minlength=len(ALL_CLASS_NAMES)
    )
    per_class = ", ".join(
        f"{counts[ALL_CLASS_NAMES.index(name)]} {name}" for name in config.classes
    )
    summary = f"{sample.num_instances} instances ({per_class})"
    if not show_gt:
        summary = "predictions only"
    elif not mask_drawn:
        summary += " | mask not drawn"
    if predictions is None or shown is None:
        summary += " | no predictions"
    else:
        below = len(predictions[0]) - len(shown[0])
        summary += f" | {len(shown[0])} predictions >= {threshold:.2f} ({below} below)"
    where = f"{sample.dataset} {sample.split} | {sample.location} | scene {sample.scene_id}"
    return [sample.sample_id, where, summary]


def _draw_header(image: np.ndarray, layout: Layout, lines: list[str]) -> None:
    """Text rows above the map, each shrunk to fit the width."""
    available = layout.width - 2 * MARGIN
    for row, message in enumerate(lines):
        font_scale = fitting_font_scale(message, available, HEADER_FONT)
        baseline = MARGIN + row * ROW_HEIGHT + 12
        draw.text(image, message, (MARGIN, baseline), INK, font_scale)
