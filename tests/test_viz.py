"""`mapdata.viz`: picture size, orientation, class colours, markers, mask tint, predictions."""

from __future__ import annotations

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.sample import make_sample
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapClass, MapInstance, MapSample
from mapdata.viz import GT_COLOURS, PRED_COLOURS, render_sample, save_png
from mapdata.viz.layout import Layout, image_width, make_layout
from mapdata.viz.legend import flow
from mapdata.viz.palette import BACKGROUND, EGO, ROI_FRAME, tinted
from mapdata.viz.render import _header_lines, line_thickness

CONFIG = GTConfig()
FOUR = GTConfig(classes=ALL_CLASS_NAMES)


def sample_of(instances: list[MapInstance], config: GTConfig = CONFIG) -> MapSample:
    return make_sample(
        sample_id="log-0/1000",
        dataset="synthetic",
        split="val",
        scene_id="log-0",
        location="nowhere",
        timestamp_ns=1000,
        ego2global=np.eye(4),
        lidar2ego=None,
        cameras=[],
        instances=instances,
        config=config,
    )


def layout_of(config: GTConfig = CONFIG, scale: int = 5) -> Layout:
    return make_layout(config, scale, len(flow(image_width(config, scale))))


def map_area(image: np.ndarray, layout: Layout) -> np.ndarray:
    return image[layout.map_slice]


def count_colour(image: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int(np.all(image == np.asarray(colour, np.uint8), axis=-1).sum())


def line(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y1]], dtype=np.float64)


# One instance per class, well apart, fully inside the default ROI.
EXAMPLE = {
    MapClass.DIVIDER: MapInstance(MapClass.DIVIDER, line(-20.0, 2.0, 20.0, 2.0)),
    MapClass.PED_CROSSING: MapInstance(
        MapClass.PED_CROSSING,
        np.array([[12.0, 6.0], [12.0, -6.0], [16.0, -6.0], [16.0, 6.0], [12.0, 6.0]]),
        True,
    ),
    MapClass.BOUNDARY: MapInstance(MapClass.BOUNDARY, line(-25.0, -8.0, 25.0, -10.0)),
}


def test_default_picture_size_is_the_upscaled_raster_plus_margins() -> None:
    layout = layout_of()
    # 200 x 100 raster pixels at 5 px each, 12 px margins; header 3 rows and the legend below.
    assert (layout.map_height, layout.map_width) == (1000, 500)
    assert layout.width == 524 and layout.map_left == 12
    image = render_sample(sample_of(list(EXAMPLE.values())), CONFIG)
    assert image.dtype == np.uint8
    assert image.shape == (layout.height, layout.width, 3)
    assert layout.height > layout.legend_top > layout.map_top + layout.map_height
    small = render_sample(sample_of([]), CONFIG, scale=2)
    assert small.shape[1] == 420  # MIN_WIDTH: 200 + 24 would not fit the legend
    assert small.shape[0] == layout_of(scale=2).height


def test_picture_is_not_blank() -> None:
    image = render_sample(sample_of(list(EXAMPLE.values())), CONFIG)
    area = map_area(image, layout_of())
    drawn = np.any(area != np.asarray(BACKGROUND, np.uint8), axis=-1).mean()
    assert 0.02 < drawn < 0.6


@pytest.mark.parametrize(
    "present",
    [combo for k in range(4) for combo in itertools.combinations(sorted(EXAMPLE), k)],
)
def test_each_class_colour_present_exactly_when_the_class_is(
    present: tuple[MapClass, ...],
) -> None:
    image = render_sample(sample_of([EXAMPLE[c] for c in present]), CONFIG)
    area = map_area(image, layout_of())
    for class_id in MapClass:
        found = count_colour(area, GT_COLOURS[class_id])
        if class_id in present:
            assert found > 200, (class_id, found)
        else:
            assert found == 0, (class_id, found)
        assert count_colour(area, PRED_COLOURS[class_id]) == 0


def test_front_is_up_and_left_is_left() -> None:
    # A short divider 25 m ahead, 10 m to the left: top-left of the map area, at
    # u = (15 - 10) m * 16.67 px/m ≈ 83, v = (30 - 25) m * 16.67 px/m ≈ 83.
    image = render_sample(sample_of([MapInstance(MapClass.DIVIDER, line(25, 10, 26, 10))]), CONFIG)
    rows, cols = np.nonzero(
        np.all(map_area(image, layout_of()) == GT_COLOURS[MapClass.DIVIDER], axis=-1)
    )
    assert abs(np.median(cols) - 83) <= 2
    # From x = 26 m (v ≈ 67) to x = 25 m (v ≈ 83), plus the end/start markers' radius.
    assert rows.min() >= 60 and rows.max() <= 90


def pixel_at(image: np.ndarray, layout: Layout, x: float, y: float) -> tuple[int, int, int]:
    u, v = np.rint(layout.to_image(np.array([[x, y]]))[0]).astype(int)
    return tuple(int(c) for c in image[v, u])


def test_start_is_a_filled_disc_and_end_a_hollow_circle() -> None:
    layout = layout_of()
    forward = render_sample(
        sample_of([MapInstance(MapClass.BOUNDARY, line(-10, 0, 10, 0))]), CONFIG, show_points=False
    )
    green = GT_COLOURS[MapClass.BOUNDARY]
    assert pixel_at(forward, layout, -10, 0) == green
    assert pixel_at(forward, layout, 10, 0) == BACKGROUND
    backward = render_sample(
        sample_of([MapInstance(MapClass.BOUNDARY, line(10, 0, -10, 0))]), CONFIG, show_points=False
    )
    assert pixel_at(backward, layout, 10, 0) == green
    assert pixel_at(backward, layout, -10, 0) == BACKGROUND


def arrow_widths(image: np.ndarray, layout: Layout, x: float) -> tuple[int, int]:
    """Green run widths a few px ahead of and behind the arrow centred at x (y = 0)."""
    u, v = np.rint(layout.to_image(np.array([[x, 0.0]]))[0]).astype(int)
    reach = round(0.8 * 1.8 * layout.scale)
    green = np.all(image == GT_COLOURS[MapClass.BOUNDARY], axis=-1)
    ahead = int(green[v - reach, u - 12 : u + 13].sum())  # toward the tip (up)
    behind = int(green[v + reach, u - 12 : u + 13].sum())  # toward the wings (down)
    return ahead, behind


def test_direction_arrows_point_along_the_line() -> None:
    # 20 m long: two arrows, centred 5 m and 15 m along; wings behind, tip ahead.
    layout = layout_of()
    forward = render_sample(
        sample_of([MapInstance(MapClass.BOUNDARY, line(-10, 0, 10, 0))]), CONFIG
    )
    ahead, behind = arrow_widths(forward, layout, -5.0)
    assert behind > ahead + 4
    backward = render_sample(
        sample_of([MapInstance(MapClass.BOUNDARY, line(10, 0, -10, 0))]), CONFIG
    )
    ahead, behind = arrow_widths(backward, layout, 5.0)
    assert ahead > behind + 4


def test_closed_ring_is_drawn_closed_with_one_marker() -> None:
    square = np.array([[0.0, 0.0], [0.0, -6.0], [6.0, -6.0], [6.0, 0.0], [0.0, 0.0]])
    layout = layout_of()
    image = render_sample(
        sample_of([MapInstance(MapClass.PED_CROSSING, square, True)]), CONFIG, show_points=False
    )
    blue = GT_COLOURS[MapClass.PED_CROSSING]
    # The closing edge (6, 0) → (0, 0) is drawn, and the start (= end) is a filled disc.
    assert pixel_at(image, layout, 3.0, 0.0) == blue
    assert pixel_at(image, layout, 0.0, 0.0) == blue
    assert count_colour(map_area(image, layout), BACKGROUND) > 0


def test_empty_sample_still_renders_frame_and_ego() -> None:
    layout = layout_of()
    image = render_sample(sample_of([]), CONFIG)
    assert image.shape == (layout.height, layout.width, 3)
    top, left = layout.map_top - 1, layout.map_left - 1
    bottom, right = layout.map_top + layout.map_height, layout.map_left + layout.map_width
    for edge in (image[top, left : right + 1], image[bottom, left : right + 1]):
        assert np.all(edge == ROI_FRAME)
    for edge in (image[top : bottom + 1, left], image[top : bottom + 1, right]):
        assert np.all(edge == ROI_FRAME)
    area = map_area(image, layout)
    assert count_colour(area, EGO) > 100
    assert pixel_at(image, layout, 0.0, 0.0) == EGO
    for colour in (*GT_COLOURS.values(), *PRED_COLOURS.values()):
        assert count_colour(area, colour) == 0


def test_mask_is_a_tint_aligned_with_the_raster_pixels() -> None:
    sample = sample_of([])
    sample.mask = np.zeros(CONFIG.raster_shape, np.uint8)
    sample.mask[MapClass.PED_CROSSING, 40:44, 60:70] = 1
    layout = layout_of()
    area = map_area(render_sample(sample, CONFIG), layout)
    tint = tinted(GT_COLOURS[MapClass.PED_CROSSING])
    block = area[40 * 5 : 44 * 5, 60 * 5 : 70 * 5]
    assert np.all(block == tint)  # no grid line crosses rows 200-219 / columns 300-349
    assert count_colour(area, tint) == 4 * 5 * 10 * 5
    plain = map_area(render_sample(sample, CONFIG, show_mask=False), layout)
    assert count_colour(plain, tint) == 0


def test_merged_mask_uses_the_grey_tint() -> None:
    config = GTConfig(merged_mask=True)
    sample = sample_of([EXAMPLE[MapClass.DIVIDER]], config)
    assert sample.mask is not None and sample.mask.shape[0] == 1
    area = map_area(render_sample(sample, config), layout_of(config))
    assert count_colour(area, tinted((120, 120, 120))) > 100


def test_predictions_add_their_colour_above_the_threshold() -> None:
    sample = sample_of([EXAMPLE[MapClass.DIVIDER]])
    predictions = (
        np.array([MapClass.BOUNDARY, MapClass.PED_CROSSING], dtype=np.int8),
        np.array([0.9, 0.2], dtype=np.float32),
        [line(-20.0, 8.0, 20.0, 8.0), line(-20.0, -8.0, 20.0, -8.0)],
    )
    layout = layout_of()
    area = map_area(render_sample(sample, CONFIG, predictions=predictions), layout)
    assert count_colour(area, PRED_COLOURS[MapClass.BOUNDARY]) > 200
    assert count_colour(area, PRED_COLOURS[MapClass.PED_CROSSING]) == 0  # 0.2 < 0.4
    assert count_colour(area, GT_COLOURS[MapClass.DIVIDER]) > 200
    low = map_area(
        render_sample(sample, CONFIG, predictions=predictions, score_threshold=0.1), layout
    )
    assert count_colour(low, PRED_COLOURS[MapClass.PED_CROSSING]) > 200
    # Dashed: along the line, some pixels between dashes stay background.
    u = np.rint(layout.to_image(np.array([[0.0, 8.0]]))[0, 0]).astype(int) - layout.map_left
    column = area[:, u]
    on = np.all(column == PRED_COLOURS[MapClass.BOUNDARY], axis=-1)
    assert 0.3 < on[200:800].mean() < 0.9


def test_predictions_far_outside_the_roi_do_not_break_drawing() -> None:
    predictions = (np.array([0]), np.array([1.0]), [line(-1e9, 0.0, 1e9, 0.0)])
    image = render_sample(sample_of([]), CONFIG, predictions=predictions)
    assert count_colour(map_area(image, layout_of()), PRED_COLOURS[MapClass.DIVIDER]) > 0


@pytest.mark.parametrize(
    ("predictions", "problem"),
    [
        ((np.array([4]), np.array([1.0]), [line(0, 0, 1, 1)]), "class id 4"),
        ((np.array([0]), np.array([1.0]), [line(0, 0, np.nan, 1)]), "not finite"),
        ((np.array([0]), np.array([1.0]), [np.zeros((1, 2))]), "polyline"),
        ((np.array([0, 1]), np.array([1.0]), [line(0, 0, 1, 1)]), "do not match"),
    ],
)
def test_bad_predictions_are_named(predictions: tuple, problem: str) -> None:
    with pytest.raises(ValueError, match=problem) as error:
        render_sample(sample_of([]), CONFIG, predictions=predictions)
    assert "log-0/1000" in str(error.value)


def test_bad_mask_shape_and_scale_are_rejected() -> None:
    sample = sample_of([])
    sample.mask = np.zeros((3, 10, 10), np.uint8)
    with pytest.raises(ValueError, match="raster shape"):
        render_sample(sample, CONFIG)
    with pytest.raises(ValueError, match="scale"):
        render_sample(sample_of([]), CONFIG, scale=0)


def test_rendering_and_png_are_deterministic(tmp_path: Path) -> None:
    sample = sample_of(list(EXAMPLE.values()))
    predictions = (np.array([0]), np.array([0.5]), [line(-10.0, 3.0, 10.0, 3.5)])
    first = render_sample(sample, CONFIG, predictions=predictions)
    second = render_sample(sample, CONFIG, predictions=predictions)
    assert np.array_equal(first, second)
    a = save_png(first, tmp_path / "a" / "x.png")
    b = save_png(second, tmp_path / "b.png")
    assert a.read_bytes() == b.read_bytes()
    assert np.array_equal(cv2.imread(str(a))[..., ::-1], first)  # RGB in, RGB out


@st.composite
def instances(draw: st.DrawFn) -> list[MapInstance]:
    count = draw(st.integers(0, 6))
    out = []
    for _ in range(count):
        k = draw(st.integers(2, 8))
        xs = draw(st.lists(st.floats(-29.0, 29.0), min_size=k, max_size=k))
        ys = draw(st.lists(st.floats(-14.0, 14.0), min_size=k, max_size=k))
        pts = np.stack([xs, ys], axis=1)
        if np.hypot(*np.diff(pts, axis=0).T).sum() < 0.5:
            continue
        out.append(MapInstance(MapClass(draw(st.integers(0, 2))), pts))
    return out


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(instances())
def test_class_colours_lie_on_their_class_lines(drawn: list[MapInstance]) -> None:
    """Every pixel of a class colour is near a line of that class (within marker reach), and a
    class colour appears iff the class does."""
    layout = layout_of()
    image = render_sample(sample_of(drawn), CONFIG)
    image[: layout.map_top - 1] = BACKGROUND  # the header and legend are not the map
    image[layout.legend_top :] = BACKGROUND
    reach = max(3.0, 0.9 * layout.scale) + 1.8 * layout.scale + line_thickness(layout.scale)
    for class_id in MapClass:
        rows, cols = np.nonzero(np.all(image == GT_COLOURS[class_id], axis=-1))
        lines = [layout.to_image(i.polyline) for i in drawn if i.class_id == class_id]
        if not lines:
            assert len(rows) == 0
            continue
        assert len(rows) > 0
        geometry = shapely.MultiLineString(lines)
        distance = shapely.distance(geometry, shapely.points(np.stack([cols, rows], 1)))
        assert distance.max() <= reach


@pytest.mark.parametrize(
    ("counts", "num_predictions"),
    [((3, 4, 4), 11), ((100, 100, 100), 150)],  # 526 px at font 0.45 (once cut off); longest
)
def test_header_text_stays_inside_the_picture(
    counts: tuple[int, int, int], num_predictions: int
) -> None:
    instances = [EXAMPLE[MapClass(c)] for c, n in enumerate(counts) for _ in range(n)]
    sample = sample_of(instances)
    sample.sample_id = "3b3570b4-7b0b-3268-a571-b0889dbf40b6/315971921659997000"
    scores = np.linspace(0.0, 1.0, num_predictions)
    predictions = (np.zeros(num_predictions, int), scores, [line(0, 0, 1, 1)] * num_predictions)
    layout = layout_of()
    image = render_sample(sample, CONFIG, predictions=predictions)
    header = image[: layout.map_top - 1]
    assert count_colour(header, BACKGROUND) < header.shape[0] * header.shape[1]  # text drawn
    right_margin = header[:, layout.width - 6 :]
    assert np.all(right_margin == np.asarray(BACKGROUND, np.uint8))


CENTERLINE = MapInstance(MapClass.CENTERLINE, line(-22.0, 9.0, 22.0, 11.0))


def legend_area(image: np.ndarray, layout: Layout) -> np.ndarray:
    return image[layout.legend_top :]


@pytest.mark.parametrize(
    "present",
    [
        combo
        for k in range(5)
        for combo in itertools.combinations([*sorted(EXAMPLE), MapClass.CENTERLINE], k)
    ],
)
def test_four_class_picture_has_a_fourth_colour_exactly_when_centerlines_are(
    present: tuple[MapClass, ...],
) -> None:
    chosen = [CENTERLINE if c == MapClass.CENTERLINE else EXAMPLE[c] for c in present]
    image = render_sample(sample_of(chosen, FOUR), FOUR)
    area = map_area(image, layout_of(FOUR))
    for class_id in MapClass:
        found = count_colour(area, GT_COLOURS[class_id])
        assert (found > 200) if class_id in present else (found == 0), (class_id, found)


def test_legend_lists_the_configs_classes_and_header_counts_centerlines() -> None:
    """The centerline colour is in a four-class picture's legend (and its class count in the
    header), not in a three-class one's, unless a shown prediction is a centerline."""
    purple = GT_COLOURS[MapClass.CENTERLINE]
    four = render_sample(sample_of([EXAMPLE[MapClass.DIVIDER], CENTERLINE], FOUR), FOUR)
    assert count_colour(legend_area(four, layout_of(FOUR)), purple) > 20
    three = render_sample(sample_of([EXAMPLE[MapClass.DIVIDER]]), CONFIG)
    assert count_colour(legend_area(three, layout_of()), purple) == 0
    predicted = (np.array([3]), np.array([0.9]), [line(-10.0, 0.0, 10.0, 0.0)])
    with_prediction = render_sample(sample_of([]), CONFIG, predictions=predicted)
    assert count_colour(map_area(with_prediction, layout_of()), PRED_COLOURS[MapClass.CENTERLINE])
    layout = make_layout(CONFIG, 5, len(flow(image_width(CONFIG, 5), ALL_CLASS_NAMES)))
    assert with_prediction.shape[0] == layout.height
    assert count_colour(legend_area(with_prediction, layout), purple) > 20


def test_header_counts_every_class_of_the_config() -> None:
    sample = sample_of([EXAMPLE[MapClass.DIVIDER], CENTERLINE, CENTERLINE], FOUR)
    summary = _header_lines(sample, FOUR, True, None, None, 0.4)[2]
    assert "3 instances (1 divider, 0 ped_crossing, 0 boundary, 2 centerline)" in summary
    three = _header_lines(sample_of([EXAMPLE[MapClass.DIVIDER]]), CONFIG, True, None, None, 0.4)
    assert "(1 divider, 0 ped_crossing, 0 boundary) |" in three[2]


def test_class_without_a_place_in_the_config_is_named() -> None:
    sample = sample_of([CENTERLINE], FOUR)
    with pytest.raises(ValueError, match="class id 3 is not one of the config's classes"):
        render_sample(sample, CONFIG, show_mask=False)
