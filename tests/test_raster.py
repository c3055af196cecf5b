"""BEV masks: orientation, known pixels, thickness bound, fill, channels."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.raster import rasterize, to_pixels
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapClass
from tests.strategies import polylines, rings

SMALL = GTConfig(roi=(0.0, 0.0, 3.0, 3.0), resolution=1.0, thickness=1)


def test_diagonal_line_lights_the_diagonal() -> None:
    # (x=2.5, y=2.5) is the centre of pixel (row 0, col 0); (0.5, 0.5) of pixel (2, 2).
    mask = rasterize([0], [np.array([[2.5, 2.5], [0.5, 0.5]])], [False], SMALL)
    assert mask.shape == (3, 3, 3)
    assert np.array_equal(mask[0], np.eye(3, dtype=np.uint8))
    assert mask[1:].sum() == 0


def test_front_is_up_and_left_is_left() -> None:
    config = GTConfig()
    # A short line 25 m ahead and 10 m to the left lands in the top-left part of the image.
    mask = rasterize([2], [np.array([[25.0, 10.0], [26.0, 10.0]])], [False], config)
    rows, cols = np.nonzero(mask[2])
    assert rows.max() < 30 and cols.max() < 30
    assert mask[2].sum() > 0 and mask[:2].sum() == 0


def test_sub_pixel_precision_is_used() -> None:
    # Two vertical-ish lines that differ by 0.4 px must not rasterize identically.
    config = GTConfig(roi=(0.0, 0.0, 10.0, 10.0), resolution=1.0, thickness=1)
    a = rasterize([0], [np.array([[9.5, 5.0], [0.5, 8.0]])], [False], config)
    b = rasterize([0], [np.array([[9.5, 5.4], [0.5, 8.4]])], [False], config)
    assert not np.array_equal(a, b)


def test_filled_crossing_and_merged_channel() -> None:
    ring = np.array([[5.0, -5.0], [5.0, 5.0], [15.0, 5.0], [15.0, -5.0], [5.0, -5.0]])
    outline = rasterize([1], [ring], [True], GTConfig())
    filled = rasterize([1], [ring], [True], GTConfig(fill_ped_crossing=True))
    assert filled[1].sum() >= 33 * 33  # the 10 m × 10 m square's area at 0.3 m/px
    assert np.all(filled[1] >= outline[1])  # the outline is drawn on top of the fill
    centre_row, centre_col = int((30 - 10) / 0.3), int((15 - 0) / 0.3)
    assert filled[1, centre_row, centre_col] == 1 and outline[1, centre_row, centre_col] == 0
    merged = rasterize([0, 1], [ring[:2], ring], [False, True], GTConfig(merged_mask=True))
    assert merged.shape == (1, 200, 100) and merged.sum() == outline[1].sum()


def test_empty_input_gives_zero_mask() -> None:
    mask = rasterize([], [], [], GTConfig())
    assert mask.shape == (3, 200, 100) and mask.dtype == np.uint8 and not mask.any()


@settings(max_examples=120, deadline=None)
@given(
    st.one_of(polylines().map(lambda p: (p, False)), rings().map(lambda r: (r, True))),
    st.sampled_from(list(MapClass)),
    st.integers(1, 5),
)
def test_lit_pixels_are_near_the_line_and_in_its_class_channel(item, class_id, thickness) -> None:
    line, closed = item
    config = GTConfig(
        roi=(-60.0, -60.0, 60.0, 60.0),
        resolution=0.5,
        thickness=thickness,
        classes=ALL_CLASS_NAMES,
    )
    mask = rasterize([class_id], [line], [closed], config)
    others = [c for c in range(len(MapClass)) if c != class_id]
    assert mask[others].sum() == 0
    rows, cols = np.nonzero(mask[class_id])
    assert len(rows) > 0
    pixel_line = shapely.LineString(to_pixels(line, config))
    centres = shapely.points(np.stack([cols, rows], axis=1).astype(np.float64))
    distance = shapely.distance(centres, pixel_line)
    assert distance.max() <= thickness / 2 + 1.0


def test_centerline_has_its_own_channel_and_joins_the_merged_mask() -> None:
    """Channel k is class k: a four-class config has a fourth channel for centerlines, which
    holds exactly what a divider on the same line would light in channel 0."""
    line = np.array([[-20.0, 3.0], [25.0, -4.0]])
    four = GTConfig(classes=ALL_CLASS_NAMES)
    mask = rasterize([MapClass.CENTERLINE], [line], [False], four)
    assert mask.shape == (4, 200, 100) and four.raster_shape == (4, 200, 100)
    assert mask[:3].sum() == 0 and mask[3].sum() > 0
    as_divider = rasterize([MapClass.DIVIDER], [line], [False], four)
    assert np.array_equal(mask[3], as_divider[0])
    merged = rasterize(
        [MapClass.CENTERLINE], [line], [False], GTConfig(classes=ALL_CLASS_NAMES, merged_mask=True)
    )
    assert merged.shape == (1, 200, 100) and np.array_equal(merged[0], mask[3])


def test_class_without_a_channel_is_named() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    with pytest.raises(ValueError, match="class id 3 has no mask channel"):
        rasterize([0, MapClass.CENTERLINE], [line, line], [False, False], GTConfig())
