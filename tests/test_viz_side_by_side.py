"""`mapdata show --side-by-side`: GT and predictions in two panels with metre axes, and score
labels that never overlap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cli import show
from mapdata.types import MapClass
from mapdata.viz import GT_COLOURS, PRED_COLOURS, render_sample, render_side_by_side
from mapdata.viz.layout import AXIS_BOTTOM, AXIS_LEFT, image_width, make_layout
from mapdata.viz.legend import flow
from mapdata.viz.render import place_score_labels
from mapdata.viz.side_by_side import GAP
from tests.test_viz import CONFIG, EXAMPLE, count_colour, line, sample_of

LAYOUT = make_layout(CONFIG, 5, len(flow(image_width(CONFIG, 5))), axes=True)
PREDICTIONS = (
    np.array([MapClass.BOUNDARY, MapClass.DIVIDER, MapClass.DIVIDER], dtype=np.int8),
    np.array([0.9, 0.8, 0.2], dtype=np.float32),
    [line(-20.0, 8.0, 20.0, 8.0), line(-20.0, -4.0, 20.0, -4.0), line(-20.0, 0.0, 20.0, 0.0)],
)


def test_gt_left_predictions_right_at_the_threshold() -> None:
    sample = sample_of(list(EXAMPLE.values()))
    image = render_side_by_side(sample, CONFIG, PREDICTIONS)
    single = render_sample(sample, CONFIG, axes=True)
    width = single.shape[1]
    assert image.shape[1] == 2 * width + GAP
    left, right = image[:, :width], image[:, width + GAP :]
    for colour in (GT_COLOURS[MapClass.DIVIDER], GT_COLOURS[MapClass.BOUNDARY]):
        # the legend's swatches hold a few GT-coloured pixels in both panels; lines many more
        assert count_colour(left, colour) > 10 * max(1, count_colour(right, colour))
    assert count_colour(right, PRED_COLOURS[MapClass.BOUNDARY]) > 200
    assert count_colour(left, PRED_COLOURS[MapClass.BOUNDARY]) < 50  # the legend only
    # The 0.2 divider is below the default threshold 0.4: only the 0.8 one is drawn.
    one = render_side_by_side(sample, CONFIG, (PREDICTIONS[0][1:2], [0.8], PREDICTIONS[2][1:2]))
    assert count_colour(one, PRED_COLOURS[MapClass.DIVIDER]) == count_colour(
        image, PRED_COLOURS[MapClass.DIVIDER]
    )


def test_axes_leave_room_and_draw_ticks() -> None:
    plain = make_layout(CONFIG, 5, len(flow(image_width(CONFIG, 5))))
    assert LAYOUT.map_left == plain.map_left + AXIS_LEFT
    assert LAYOUT.legend_top == plain.legend_top + AXIS_BOTTOM
    image = render_sample(sample_of([]), CONFIG, axes=True)
    left_strip = image[LAYOUT.map_top : LAYOUT.map_top + LAYOUT.map_height, : LAYOUT.map_left]
    below = image[LAYOUT.map_top + LAYOUT.map_height : LAYOUT.legend_top, LAYOUT.map_slice[1]]
    # x labels 30, 20, ..., -30 with their ticks; y labels 10, 0, -10 and the axis names
    assert _inked(left_strip) > 200 and _inked(below) > 200
    no_axes = render_sample(sample_of([]), CONFIG)
    assert _inked(no_axes[plain.map_slice[0], : plain.map_left - 1]) == 0


def _inked(image: np.ndarray) -> int:
    """Pixels darker than mid grey: text and ticks (anti-aliased, so not all exactly INK)."""
    return int((image.max(axis=-1) < 128).sum())


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 1.0),
            st.floats(-29.0, 29.0),
            st.floats(-14.0, 14.0),
            st.floats(-29.0, 29.0),
            st.floats(-14.0, 14.0),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_score_labels_never_overlap_and_stay_in_the_map(
    lines: list[tuple[float, float, float, float, float]],
) -> None:
    labels = [(score, LAYOUT.to_image(line(*ends))) for score, *ends in lines]
    placed = place_score_labels(LAYOUT, labels)
    boxes = [box for _, _, box in placed if box is not None]
    rows, cols = LAYOUT.map_slice
    for i, (l0, t0, r0, b0) in enumerate(boxes):
        assert cols.start <= l0 and r0 < cols.stop and rows.start <= t0 and b0 < rows.stop
        for l1, t1, r1, b1 in boxes[i + 1 :]:
            assert r0 < l1 or r1 < l0 or b0 < t1 or b1 < t0
    # The highest score always gets its label (nothing is placed before it).
    best = max(range(len(lines)), key=lambda i: lines[i][0])
    assert placed[best][2] is not None or not _fits_anywhere(labels[best][1])


def _fits_anywhere(pixels: np.ndarray) -> bool:
    return place_score_labels(LAYOUT, [(1.0, pixels)])[0][2] is not None


def test_labels_of_identical_lines_are_left_out_not_stacked() -> None:
    same = LAYOUT.to_image(line(0.0, -5.0, 0.0, 5.0))
    placed = place_score_labels(LAYOUT, [(0.5 + i / 100, same) for i in range(30)])
    kept = [text for text, _, box in placed if box is not None]
    assert 1 <= len(kept) < 30
    assert "0.79" in kept  # the highest score is placed first


def test_show_side_by_side_needs_predictions(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert show.main([str(tmp_path), "--side-by-side"]) == 2
    assert "--side-by-side needs --pred" in capsys.readouterr().err
