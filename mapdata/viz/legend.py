"""The legend under the map: every symbol of the picture with its meaning, laid out in rows.

The class lines listed are the picture's classes (the cache config's, plus any class only the
shown predictions have), so a four-class cache's picture has a fourth, centerline entry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES, MapClass
from mapdata.viz import draw
from mapdata.viz.layout import FONT_SCALE, MARGIN, ROW_HEIGHT, Layout, text_width
from mapdata.viz.palette import (
    BACKGROUND,
    EGO,
    GRID,
    GT_COLOURS,
    INK,
    PRED_COLOURS,
    ROI_FRAME,
    Colour,
    tinted,
)

SWATCH = 22  # px
SWATCH_GAP = 5  # px between a swatch and its label
ITEM_GAP = 14  # px between items


@dataclass(frozen=True)
class LegendItem:
    kind: str  # which swatch to draw: line, pred, start, end, arrow, points, tint, frame, ego
    label: str
    colour: Colour = INK
    classes: tuple[str, ...] = ()  # "pred": one dash per class, in its prediction colour


def legend_items(classes: Sequence[str] = CLASS_NAMES) -> tuple[LegendItem, ...]:
    """The items of a picture of `classes` (names, in id order)."""
    lines = (
        LegendItem("line", name, GT_COLOURS[MapClass(ALL_CLASS_NAMES.index(name))])
        for name in classes
    )
    predictions = LegendItem("pred", "prediction (score)", INK, tuple(classes))
    return (*lines, predictions, *SYMBOLS)


SYMBOLS: tuple[LegendItem, ...] = (
    LegendItem("start", "start"),
    LegendItem("end", "end"),
    LegendItem("arrow", "direction"),
    LegendItem("points", "resampled points"),
    LegendItem("tint", "BEV mask", GT_COLOURS[MapClass.DIVIDER]),
    LegendItem("frame", "ROI, grid 10 m", ROI_FRAME),
    LegendItem("ego", "ego", EGO),
)


def item_width(item: LegendItem) -> int:
    return SWATCH + SWATCH_GAP + text_width(item.label)


def flow(width: int, classes: Sequence[str] = CLASS_NAMES) -> list[list[tuple[LegendItem, int]]]:
    """Items of a picture of `classes` placed left to right, wrapping at the image width:
    rows of (item, left x)."""
    rows: list[list[tuple[LegendItem, int]]] = [[]]
    x = MARGIN
    for item in legend_items(classes):
        w = item_width(item)
        if rows[-1] and x + w > width - MARGIN:
            rows.append([])
            x = MARGIN
        rows[-1].append((item, x))
        x += w + ITEM_GAP
    return rows


def draw_legend(image: np.ndarray, layout: Layout, classes: Sequence[str] = CLASS_NAMES) -> None:
    for row_index, row in enumerate(flow(layout.width, classes)):
        middle = layout.legend_top + row_index * ROW_HEIGHT + ROW_HEIGHT // 2
        for item, x in row:
            _swatch(image, item, x, middle)
            draw.text(image, item.label, (x + SWATCH + SWATCH_GAP, middle + 5), INK, FONT_SCALE)


def _swatch(image: np.ndarray, item: LegendItem, x: int, middle: int) -> None:
    line = np.array([[x, middle], [x + SWATCH, middle]], dtype=np.float64)
    centre = np.array([x + SWATCH / 2, middle], dtype=np.float64)
    if item.kind == "line":
        draw.polyline(image, line, item.colour, 3)
    elif item.kind == "pred":
        step = (SWATCH + 3) // max(1, len(item.classes))  # 8 px for three classes, 6 for four
        for i, name in enumerate(item.classes):
            colour = PRED_COLOURS[MapClass(ALL_CLASS_NAMES.index(name))]
            dash = np.array([[x + step * i, middle], [x + step * i + step - 3, middle]], float)
            draw.polyline(image, dash, colour, 2)
    elif item.kind == "start":
        draw.disc(image, centre, 4.5, EGO, INK)
    elif item.kind == "end":
        draw.ring(image, centre, 4.5, EGO, BACKGROUND)
    elif item.kind == "arrow":
        draw.polyline(image, line, EGO, 2)
        draw.direction_arrows(image, line, EGO, 6.0, SWATCH * 2)
    elif item.kind == "points":
        draw.polyline(image, line, EGO, 1)
        draw.dots(image, np.array([[x + 3, middle], [x + 11, middle], [x + 19, middle]]), 1.5, INK)
    elif item.kind == "tint":
        image[middle - 6 : middle + 6, x : x + SWATCH] = tinted(item.colour)
    elif item.kind == "frame":
        image[middle - 6 : middle + 6, x : x + SWATCH] = GRID
        image[middle - 6 : middle + 6, x + SWATCH // 2] = ROI_FRAME
        image[middle, x : x + SWATCH] = ROI_FRAME
    elif item.kind == "ego":
        triangle = np.array([[[x + 11, middle - 7], [x + 5, middle + 6], [x + 17, middle + 6]]])
        draw.fill(image, triangle.astype(np.float64), item.colour)
    else:
        raise ValueError(f"unknown legend item kind {item.kind!r}")
