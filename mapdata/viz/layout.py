"""Where things go in a picture: the map area (the ROI, upscaled), header and legend rows.

The map area is the BEV raster grid upscaled by `scale` image pixels per raster pixel, so the
mask overlay and the drawn lines line up exactly: raster pixel (r, c) covers image rows
map_top + r·scale … + scale − 1 and the matching columns. Orientation is the mask's: x forward
is up, y left is left.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mapdata.types import GTConfig

FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.45
ROW_HEIGHT = 18  # px per text row
MARGIN = 12  # px around the map area
HEADER_ROWS = 3  # sample id; dataset, split, location, counts; predictions
MIN_WIDTH = 420  # px, so the header and legend stay readable for narrow ROIs
MAX_COORD = 1.0e6  # px; coordinates beyond are clamped so OpenCV's fixed point never overflows
SHIFT_BITS = 4  # OpenCV fixed-point fraction bits (1/16 px)
AXIS_LEFT = 30  # px left of the map for the x (forward) tick labels, when axes are drawn
AXIS_BOTTOM = 28  # px below the map for the y (left) tick labels and the axis names


@dataclass(frozen=True)
class Layout:
    """Pixel geometry of one picture; `to_image` maps GT-frame metres to image pixels."""

    roi: tuple[float, float, float, float]
    resolution: float
    scale: int
    map_left: int
    map_top: int
    map_width: int
    map_height: int
    width: int
    height: int
    legend_top: int

    @property
    def px_per_metre(self) -> float:
        return self.scale / self.resolution

    @property
    def map_slice(self) -> tuple[slice, slice]:
        """(rows, cols) of the map area, for indexing the image."""
        return (
            slice(self.map_top, self.map_top + self.map_height),
            slice(self.map_left, self.map_left + self.map_width),
        )

    def to_image(self, points: np.ndarray) -> np.ndarray:
        """[K, ≥2] GT-frame points (metres) → float64 [K, 2] OpenCV (u, v), pixel centres at
        integers, clamped to ±MAX_COORD."""
        _, _, x_max, y_max = self.roi
        pts = np.asarray(points, dtype=np.float64)
        u = self.map_left + (y_max - pts[:, 1]) * self.px_per_metre - 0.5
        v = self.map_top + (x_max - pts[:, 0]) * self.px_per_metre - 0.5
        return np.clip(np.stack([u, v], axis=1), -MAX_COORD, MAX_COORD)


def fixed_point(pixels: np.ndarray) -> np.ndarray:
    """Float (u, v) pixels → int32 OpenCV fixed point with SHIFT_BITS fraction bits."""
    return np.rint(np.asarray(pixels) * (1 << SHIFT_BITS)).astype(np.int32)


def text_width(text: str, font_scale: float = FONT_SCALE) -> int:
    ascii_text = text.encode("ascii", "replace").decode("ascii")
    (width, _), _ = cv2.getTextSize(ascii_text, FONT, font_scale, 1)
    return int(width)


def fitting_font_scale(text: str, max_width: int, font_scale: float = FONT_SCALE) -> float:
    """The largest font scale ≤ `font_scale`, in steps of 0.025, at which `text` fits in
    `max_width` px (OpenCV's text width is not proportional to the scale); at least 0.2."""
    while font_scale > 0.2 and text_width(text, font_scale) > max_width:
        font_scale = round(font_scale - 0.025, 3)
    return font_scale


def check_scale(scale: int) -> None:
    if isinstance(scale, bool) or not isinstance(scale, int) or not 1 <= scale <= 32:
        raise ValueError(f"scale must be an int in [1, 32] px per raster pixel, got {scale!r}")


def image_width(config: GTConfig, scale: int) -> int:
    """Width of a picture: the map area and its margins, at least MIN_WIDTH."""
    check_scale(scale)
    return max(config.raster_shape[2] * scale + 2 * MARGIN, MIN_WIDTH)


def make_layout(config: GTConfig, scale: int, legend_rows: int, *, axes: bool = False) -> Layout:
    """The layout of a picture of `config`'s ROI at `scale` px per raster pixel, with
    `legend_rows` rows of legend below the map (the legend's flow at `image_width` says how
    many); `axes` leaves room for metre tick labels left of and below the map."""
    _, height, width = config.raster_shape
    map_width, map_height = width * scale, height * scale
    axis_left, axis_bottom = (AXIS_LEFT, AXIS_BOTTOM) if axes else (0, 0)
    total_width = image_width(config, scale) + axis_left
    map_top = MARGIN + HEADER_ROWS * ROW_HEIGHT + MARGIN // 2
    legend_top = map_top + map_height + MARGIN + axis_bottom
    return Layout(
        roi=config.roi,
        resolution=float(config.resolution),
        scale=scale,
        map_left=axis_left + (total_width - axis_left - map_width) // 2,
        map_top=map_top,
        map_width=map_width,
        map_height=map_height,
        width=total_width,
        height=legend_top + legend_rows * ROW_HEIGHT + MARGIN // 2,
        legend_top=legend_top,
    )
