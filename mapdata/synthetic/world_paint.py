"""The ground of a synthetic world painted from above: asphalt, kerbs, sidewalk, grass, lane
markings and zebra crossings, as BGR patches in world coordinates for the camera renderer.

A `RoadWorld` holds the map geometry a writer also writes to its map files (drivable area,
painted lines, crossings); `GroundPainter` turns it into square top-down patches around a point
at `PATCH_RESOLUTION`, the last few cached. Patch centres snap to a grid, so a patch depends on
where it is, never on which frame asked for it first.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
import shapely

# BGR colours of the ground materials and of the paint.
GRASS = (58, 112, 78)
SIDEWALK = (150, 153, 156)
KERB = (192, 194, 196)
ASPHALT = (74, 74, 77)
WHITE_PAINT = (222, 226, 228)
YELLOW_PAINT = (42, 172, 214)

KERB_WIDTH = 0.25  # m of light concrete at the edge of the drivable area
SIDEWALK_WIDTH = 2.5  # m of sidewalk beyond the kerb, then grass
LINE_WIDTH = 0.15  # m, lane markings
DOUBLE_LINE_GAP = 0.18  # m between the two lines of a double marking
DASH_LENGTH, DASH_GAP = 3.0, 6.0  # m
STRIPE_WIDTH, STRIPE_GAP = 0.5, 0.5  # m, zebra crossing bars

PATCH_RESOLUTION = 0.05  # m per patch pixel
PATCH_SNAP = 10.0  # m: patch centres lie on this grid, and the grain repeats with this period
VIEW_RADIUS = 50.0  # m of ground every patch covers around its requested point
PATCH_HALF_SIZE = 60.0  # m: VIEW_RADIUS + PATCH_SNAP / sqrt(2), up to a multiple of PATCH_SNAP
GRAIN_STRENGTH = 0.12  # standard deviation of the multiplicative grain of every surface
_SUBPIXEL_BITS = 3
# The cameras of one frame sit up to a few metres apart, so their patches may differ.
_CACHED_PATCHES = 4


@dataclass(frozen=True)
class Marking:
    """A painted line: its points (world metres, [K, 2]), colour, dashed or solid, and width."""

    points: np.ndarray
    colour: tuple[int, int, int] = WHITE_PAINT
    dashed: bool = False
    width: float = LINE_WIDTH


@dataclass(frozen=True)
class RoadWorld:
    """The map geometry that is painted: drivable polygons, markings, crossing polygons."""

    drivable: list[shapely.Polygon]
    markings: list[Marking]
    crossings: list[np.ndarray]


@dataclass(frozen=True)
class Patch:
    """A painted square of ground: BGR pixels and the affine map world (x, y, 1) -> pixel."""

    image: np.ndarray
    world_to_pixel: np.ndarray  # [3, 3]; pixel centres at integer coordinates


def offset_line(points: np.ndarray, offset: float) -> np.ndarray:
    """The polyline moved `offset` metres to its left (vertex normals of the mean tangents)."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    return points + offset * np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def double_marking(
    points: np.ndarray, colour: tuple[int, int, int], dashed: tuple[bool, bool] = (False, False)
) -> list[Marking]:
    """Two parallel lines either side of `points`, left then right (a double divider)."""
    half = (DOUBLE_LINE_GAP + LINE_WIDTH) / 2
    return [
        Marking(offset_line(points, side * half), colour, dash)
        for side, dash in zip((1.0, -1.0), dashed, strict=True)
    ]


def _dashes(points: np.ndarray) -> np.ndarray:
    """The dashes of a dashed line as short polylines [D, 4, 2], phase 0 at its first point."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    starts = np.arange(0.0, cum[-1], DASH_LENGTH + DASH_GAP)
    ends = np.minimum(starts + DASH_LENGTH, cum[-1])
    s = starts[:, None] + np.linspace(0.0, 1.0, 4)[None, :] * (ends - starts)[:, None]
    return np.stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])], axis=-1)


def zebra_stripes(crossing: np.ndarray, road: shapely.Geometry) -> list[np.ndarray]:
    """The bars of a zebra crossing: parallel to the crossing's short side (the direction of
    traffic), side by side along its long side, clipped to its polygon and to the road."""
    polygon = shapely.make_valid(shapely.Polygon(crossing))
    rectangle = np.asarray(shapely.oriented_envelope(polygon).exterior.coords)[:4]
    edge_a, edge_b = rectangle[1] - rectangle[0], rectangle[2] - rectangle[1]
    short, long = (
        (edge_a, edge_b)
        if np.linalg.norm(edge_a) <= np.linalg.norm(edge_b)
        else (
            edge_b,
            edge_a,
        )
    )
    length = float(np.linalg.norm(long))
    if length < STRIPE_WIDTH or np.linalg.norm(short) < 1e-6:
        return []
    along = long / length
    centre = rectangle.mean(axis=0)
    period = STRIPE_WIDTH + STRIPE_GAP
    count = int(np.floor(length / period + 1e-6))
    offsets = (np.arange(count) - (count - 1) / 2) * period
    corners = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    bars = (
        centre
        + (offsets[:, None, None] + corners[None, :, 1:2] * STRIPE_WIDTH) * along
        + corners[None, :, 0:1] * short * 1.2
    )
    clipped = shapely.intersection(shapely.polygons(bars), shapely.intersection(polygon, road))
    result = []
    for piece in shapely.get_parts(clipped):
        if isinstance(piece, shapely.Polygon) and piece.area > 1e-4:
            result.append(np.asarray(piece.exterior.coords)[:-1])
    return result


def grain_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """A seamless (periodic) grain tile [size, size], uint8 around 128 (x 1/128 is the factor):
    1/f noise from random phases (blotches) plus a little white noise (grit)."""
    freq = np.fft.fftfreq(size)
    radius = np.hypot(freq[:, None], freq[None, :])
    amplitude = np.where(radius > 0, np.maximum(radius, 1.0 / size) ** -1.0, 0.0)
    field = np.fft.ifft2(amplitude * np.exp(2j * np.pi * rng.uniform(size=(size, size)))).real
    field = field / field.std() + 0.5 * rng.standard_normal((size, size))
    field *= GRAIN_STRENGTH * 128.0 / field.std()
    return np.clip(128.0 + field, 0, 255).astype(np.uint8)


def _bounds(parts: list[np.ndarray]) -> np.ndarray:
    """[N, 4] min x, min y, max x, max y of point arrays."""
    if not parts:
        return np.zeros((0, 4))
    return np.array([[*p.min(axis=0), *p.max(axis=0)] for p in parts])


class GroundPainter:
    """Top-down BGR patches of one `RoadWorld`, one cached at a time (frames come in order)."""

    def __init__(self, world: RoadWorld, seed: int) -> None:
        road = shapely.union_all(world.drivable) if world.drivable else shapely.Polygon()
        self._layers = [
            (shapely.buffer(road, KERB_WIDTH + SIDEWALK_WIDTH, quad_segs=4), SIDEWALK),
            (shapely.buffer(road, KERB_WIDTH, quad_segs=4), KERB),
            (road, ASPHALT),
        ]
        lines: dict[tuple[tuple[int, int, int], float], list[np.ndarray]] = {}
        for marking in world.markings:
            if len(marking.points) < 2:
                continue
            pieces = list(_dashes(marking.points)) if marking.dashed else [marking.points]
            lines.setdefault((marking.colour, marking.width), []).extend(pieces)
        self._lines = [(style, pieces, _bounds(pieces)) for style, pieces in lines.items()]
        crossings = [shapely.make_valid(shapely.Polygon(c)) for c in world.crossings]
        areas = shapely.intersection(np.array(crossings, dtype=object), road)
        # The crossing's asphalt goes over the lane markings, its bars over the asphalt.
        self._crossings = [
            np.asarray(part.exterior.coords)[:-1]
            for part in shapely.get_parts(shapely.get_parts(areas))
            if isinstance(part, shapely.Polygon) and part.area > 1e-4
        ]
        self._crossing_bounds = _bounds(self._crossings)
        self._stripes = [
            bar for crossing in world.crossings for bar in zebra_stripes(crossing, road)
        ]
        self._stripe_bounds = _bounds(self._stripes)
        self._size = round(2 * PATCH_HALF_SIZE / PATCH_RESOLUTION)
        # Patch corners lie on the PATCH_SNAP grid, so one tiling fits every patch.
        tile = grain_texture(np.random.default_rng([seed, 0]), round(PATCH_SNAP / PATCH_RESOLUTION))
        reps = -(-self._size // len(tile))
        grain = np.tile(tile, (reps, reps))[: self._size, : self._size]
        self._grain = cv2.merge([grain, grain, grain])
        self._cache: OrderedDict[tuple[int, int], Patch] = OrderedDict()

    def patch_around(self, xy: np.ndarray) -> Patch:
        """The patch covering at least `VIEW_RADIUS` around `xy` (world metres)."""
        key = (int(np.floor(xy[0] / PATCH_SNAP + 0.5)), int(np.floor(xy[1] / PATCH_SNAP + 0.5)))
        if key not in self._cache:
            self._cache[key] = self._paint(np.array(key, float) * PATCH_SNAP)
            if len(self._cache) > _CACHED_PATCHES:
                self._cache.popitem(last=False)
        self._cache.move_to_end(key)
        return self._cache[key]

    def _paint(self, centre: np.ndarray) -> Patch:
        x0, y1 = centre[0] - PATCH_HALF_SIZE, centre[1] + PATCH_HALF_SIZE
        box = (x0, centre[1] - PATCH_HALF_SIZE, centre[0] + PATCH_HALF_SIZE, y1)
        scale = 1.0 / PATCH_RESOLUTION
        world_to_pixel = np.array([[scale, 0.0, -x0 * scale], [0.0, -scale, y1 * scale], [0, 0, 1]])
        fixed = float(1 << _SUBPIXEL_BITS)

        def pixels(points: np.ndarray) -> np.ndarray:
            xy = np.stack([(points[:, 0] - x0) * scale, (y1 - points[:, 1]) * scale], axis=1)
            return np.round(xy * fixed).astype(np.int32)

        image = np.empty((self._size, self._size, 3), np.uint8)
        cv2.rectangle(image, (0, 0), (self._size, self._size), GRASS, cv2.FILLED)
        for geometry, colour in self._layers:
            for polygon in shapely.get_parts(shapely.clip_by_rect(geometry, *box)):
                if not isinstance(polygon, shapely.Polygon) or polygon.is_empty:
                    continue
                rings = [polygon.exterior, *polygon.interiors]
                contours = [pixels(np.asarray(ring.coords)) for ring in rings]
                cv2.fillPoly(image, contours, colour, cv2.LINE_AA, _SUBPIXEL_BITS)
        inside = _overlapping(box)
        for (colour, width), pieces, bounds in self._lines:
            chosen = [pixels(pieces[i]) for i in np.flatnonzero(inside(bounds))]
            if chosen:
                thickness = max(1, round(width * scale))
                cv2.polylines(image, chosen, False, colour, thickness, cv2.LINE_AA, _SUBPIXEL_BITS)
        for polygons, bounds, colour in (
            (self._crossings, self._crossing_bounds, ASPHALT),
            (self._stripes, self._stripe_bounds, WHITE_PAINT),
        ):
            for index in np.flatnonzero(inside(bounds)):
                contour = pixels(polygons[index])
                cv2.fillPoly(image, [contour], colour, cv2.LINE_AA, _SUBPIXEL_BITS)
        cv2.multiply(image, self._grain, dst=image, scale=1.0 / 128.0)
        return Patch(image=image, world_to_pixel=world_to_pixel)


def _overlapping(box: tuple[float, float, float, float]):
    """A test of [N, 4] bounds against `box` (min x, min y, max x, max y)."""

    def test(bounds: np.ndarray) -> np.ndarray:
        return (
            (bounds[:, 0] <= box[2])
            & (bounds[:, 2] >= box[0])
            & (bounds[:, 1] <= box[3])
            & (bounds[:, 3] >= box[1])
        )

    return test
