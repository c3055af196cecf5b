"""Track ids of one scene's instances (docs/tracks.md, "The rule"), for every converter.

The map is static: two instances that come from the same map element lie on the same
world-frame line wherever both are visible. So each instance's polyline is moved back into the
world frame and compared, class by class, with the last world-frame line seen under each id of
the scene so far; the length of the new line lying within `TOLERANCE_M` of an old one is their
overlap. Frames are taken in time order; in each frame, pairs whose overlap reaches the
threshold are matched one to one, largest overlap first (overlaps quantized to `QUANTUM_M`, so
float noise cannot reorder them; ties go to the older id, then to the earlier instance), and an
unmatched instance opens the next id of the scene (0, 1, 2, ... in first-appearance order).
Nothing depends on anything but the scene's own frames, so ids do not depend on workers,
executor, shard order or resumes (converters always pass the whole scene).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely

from mapdata.geometry import Frame
from mapdata.types import Discard, MapSample

TOLERANCE_M = 0.05  # a point of a new line within this of an old line lies on it
MIN_OVERLAP_M = 1.0  # overlap that always matches ...
MIN_OVERLAP_SHARE = 0.5  # ... or this share of the shorter line's length, if less
QUANTUM_M = 0.01  # overlaps are compared in whole centimetres
REACH_MARGIN_M = 1.0  # prolong a previous frame's line by the ego's motion plus this

WorldLines = Callable[[MapSample], np.ndarray]
"""World xy (float64 `[V, 2]`) of all a sample's polyline vertices, line after line in
instance order (the lines are split by `MapSample.instance_polyline`'s lengths)."""


def planar_world_lines(origin: str) -> WorldLines:
    """World xy of a sample's polylines for GT built in a planar frame (`Frame.from_pose`:
    nuScenes, whose GT is 2D in the ego or lidar frame)."""

    def lines(sample: MapSample) -> np.ndarray:
        polylines = sample.instance_polyline
        if not len(polylines):
            return np.zeros((0, 2))
        frame = Frame.from_pose(sample.ego2global, origin, sample.lidar2ego)
        cos, sin = np.cos(frame.heading), np.sin(frame.heading)
        cx, cy = frame.center_xy
        # All vertices at once: the same per-vertex floats as line by line.
        p = np.concatenate(polylines)[:, :2].astype(np.float64)
        x, y = p[:, 0], p[:, 1]
        return np.stack([x * cos - y * sin + cx, x * sin + y * cos + cy], axis=1)

    return lines


def se3_world_lines(sample: MapSample) -> np.ndarray:
    """World xy of a sample's polylines for GT moved with the full SE(3) ego pose (AV2)."""
    polylines = sample.instance_polyline
    if not len(polylines):
        return np.zeros((0, 2))
    pose = np.asarray(sample.ego2global, np.float64)
    # All vertices at once: the same per-vertex floats as line by line.
    p = np.concatenate(polylines).astype(np.float64)
    x = p[:, 0] * pose[0, 0] + p[:, 1] * pose[0, 1] + p[:, 2] * pose[0, 2] + pose[0, 3]
    y = p[:, 0] * pose[1, 0] + p[:, 1] * pose[1, 1] + p[:, 2] * pose[1, 2] + pose[1, 3]
    return np.stack([x, y], axis=1)


@dataclass(frozen=True)
class _SceneLines:
    """Every world line of a scene's frames, one after another, with what the matching needs
    of each, computed in one shapely call per quantity for the whole scene (the same values
    as frame by frame): the line, its GEOS length and bounds, its `TOLERANCE_M` buffer, and
    the length an id keeps for it (numpy's sum of its segments' `hypot`)."""

    points: np.ndarray
    first_point: np.ndarray  # scene line j is points[first_point[j]:first_point[j + 1]]
    classes: np.ndarray
    lines: np.ndarray
    lengths: np.ndarray
    bounds: np.ndarray
    buffers: np.ndarray
    buffer_bounds: np.ndarray
    kept_lengths: np.ndarray
    starts: np.ndarray  # frame k's lines are starts[k]:starts[k + 1]

    @staticmethod
    def of(samples: Sequence[MapSample], world_lines: WorldLines) -> _SceneLines | None:
        """The scene's lines; None if its frames have none."""
        sizes = [len(line) for sample in samples for line in sample.instance_polyline]
        if not sizes:
            return None
        points = np.concatenate([world_lines(sample) for sample in samples])
        sizes_array = np.array(sizes, np.int64)
        owner = np.repeat(np.arange(len(sizes)), sizes_array)
        lines = np.asarray(shapely.linestrings(points, indices=owner), object)
        buffers = np.asarray(shapely.buffer(lines, TOLERANCE_M), object)
        shapely.prepare(buffers)  # once per scene; a buffer serves every later frame
        counts = [len(sample.instance_polyline) for sample in samples]
        return _SceneLines(
            points=points,
            first_point=np.concatenate([[0], np.cumsum(sizes_array)]),
            classes=np.concatenate(
                [np.asarray(sample.instance_class, np.int64) for sample in samples]
            ),
            lines=lines,
            lengths=shapely.length(lines),
            bounds=shapely.bounds(lines).reshape(-1, 4),
            buffers=buffers,
            buffer_bounds=shapely.bounds(buffers).reshape(-1, 4),
            kept_lengths=_kept_lengths(points, sizes_array),
            starts=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        )

    def coords(self, line: int) -> np.ndarray:
        """World xy of scene line `line`."""
        return self.points[self.first_point[line] : self.first_point[line + 1]]


def _kept_lengths(points: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Each line's numpy sum of its segments' `hypot` (lines of `sizes` vertices, one after
    another in `points`). The lines with the same number of segments are summed as the rows
    of one array: numpy sums a row as it sums the row alone (pairwise, along the fast axis),
    so these are the floats of one `.sum()` per line."""
    step = np.diff(points, axis=0)
    segments = np.hypot(step[:, 0], step[:, 1])
    first = np.cumsum(sizes) - sizes  # a line's first segment is segments[first]
    kept = np.zeros(len(sizes))
    for count in np.unique(sizes - 1).tolist():
        if count > 0:
            which = np.flatnonzero(sizes - 1 == count)
            kept[which] = segments[first[which, None] + np.arange(count)].sum(axis=1)
    return kept


class _Tracks:
    """The ids opened so far in a scene: class, the scene line last seen under the id, that
    line's buffer bounds and the frame it was seen in; arrays indexed by id, `count` entries
    in use (a scene opens at most one id per line, so they are allocated once)."""

    def __init__(self, scene: _SceneLines) -> None:
        self.scene = scene
        self.count = 0
        self.classes = np.zeros(len(scene.classes), np.int64)
        self.line = np.zeros(len(scene.classes), np.int64)
        self.last_frame = np.zeros(len(scene.classes), np.int64)
        self.buffer_bounds = np.zeros((len(scene.classes), 4))

    def __len__(self) -> int:
        return self.count

    def update(self, ids: np.ndarray, first_line: int, frame: int) -> None:
        """Record a frame's lines (scene lines `first_line`, ...) under `ids` (new ids are
        `count`, `count` + 1, ...)."""
        if not len(ids):
            return
        self.count = max(self.count, int(ids.max()) + 1)
        where = first_line + np.arange(len(ids))
        self.classes[ids] = self.scene.classes[where]
        self.line[ids] = where
        self.buffer_bounds[ids] = self.scene.buffer_bounds[where]
        self.last_frame[ids] = frame


def _boxes_meet(tracks: _Tracks, first: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
    """(instance, track) pairs of one class whose boxes (the instance's line, the id's last
    buffer) meet; instances of scene lines `first`:`stop`, numbered from 0."""
    if len(tracks) == 0 or stop == first:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    scene = tracks.scene
    classes, bounds = scene.classes[first:stop], scene.bounds[first:stop]
    same = classes[:, None] == tracks.classes[None, : len(tracks)]
    t = tracks.buffer_bounds[: len(tracks)]
    meet = (
        (bounds[:, None, 0] <= t[None, :, 2])
        & (t[None, :, 0] <= bounds[:, None, 2])
        & (bounds[:, None, 1] <= t[None, :, 3])
        & (t[None, :, 1] <= bounds[:, None, 3])
    )
    instance, track = np.nonzero(same & meet)
    return instance, track


def _extended(coords: np.ndarray, reach: float) -> np.ndarray:
    """An open line with its first and last segments prolonged by `reach` metres (a closed or
    degenerate end is left as it is)."""
    if len(coords) < 2 or (coords[0] == coords[-1]).all():
        return coords
    result = [coords]
    for end, inner, where in ((coords[0], coords[1], 0), (coords[-1], coords[-2], 1)):
        step = end - inner
        norm = float(np.hypot(*step))
        if norm > 0:
            tip = (end + step / norm * reach)[None]
            result = [tip, *result] if where == 0 else [*result, tip]
    return np.concatenate(result)


def _assign(
    ids: np.ndarray,
    taken: np.ndarray,
    instance: np.ndarray,
    track: np.ndarray,
    overlap: np.ndarray,
    shorter: np.ndarray,
) -> None:
    """Match pairs whose overlap reaches the threshold, largest first (older id, then earlier
    instance, on ties), one to one, into `ids` and `taken`. A frame has a few dozen pairs, so
    this runs on Python floats: `round` rounds half to even as `np.round` does, and the other
    operations are the same IEEE ones, so the quanta are those of the array expressions."""
    ranked = []
    for i, t, length, short in zip(
        instance.tolist(), track.tolist(), overlap.tolist(), shorter.tolist(), strict=True
    ):
        quanta = round(length / QUANTUM_M)
        if quanta > 0 and quanta >= round(
            min(MIN_OVERLAP_M, MIN_OVERLAP_SHARE * short) / QUANTUM_M
        ):
            ranked.append((-quanta, t, i))
    ranked.sort()
    matched: set[int] = set()
    for _, t, i in ranked:
        if i not in matched and not taken[t]:
            matched.add(i)
            ids[i] = t
            taken[t] = True


def _overlaps(lines: np.ndarray, lengths: np.ndarray, buffers: np.ndarray) -> np.ndarray:
    """Length of each line within its buffer: the length of their intersection, which is the
    line's own length when the buffer contains it properly and 0 when they do not meet; both
    are decided by (much cheaper) predicates on the (prepared) buffer first."""
    overlap = np.zeros(len(lines))
    inside = shapely.contains_properly(buffers, lines)
    overlap[inside] = lengths[inside]
    rest = np.flatnonzero(~inside)
    rest = rest[shapely.intersects(buffers[rest], lines[rest])]
    overlap[rest] = shapely.length(shapely.intersection(lines[rest], buffers[rest]))
    return overlap


def _frame_ids(tracks: _Tracks, frame: int, reach: float) -> np.ndarray:
    """One frame's ids; `tracks` updated with the frame's lines. `reach`: how far the ego
    moved since the previous frame, plus `REACH_MARGIN_M`."""
    scene = tracks.scene
    first, stop = int(scene.starts[frame]), int(scene.starts[frame + 1])
    lines, lengths = scene.lines[first:stop], scene.lengths[first:stop]
    classes = scene.classes[first:stop]
    ids = np.full(stop - first, -1, np.int64)
    taken = np.zeros(len(tracks), bool)
    # 1. Overlap with the last line seen under each id.
    instance, track = _boxes_meet(tracks, first, stop)
    if len(instance):
        old = tracks.line[track]
        overlap = _overlaps(lines[instance], lengths[instance], scene.buffers[old])
        shorter = np.minimum(lengths[instance], scene.kept_lengths[old])
        _assign(ids, taken, instance, track, overlap, shorter)
    # 2. A piece that slid along its element past its old extent (a short piece cut by the
    # ROI): overlap with the previous frame's unmatched lines prolonged by `reach`.
    free = np.flatnonzero(ids < 0)
    recent = np.flatnonzero((tracks.last_frame[: len(tracks)] == frame - 1) & ~taken)
    if len(free) and len(recent):
        pair_free, pair_recent = np.nonzero(
            classes[free][:, None] == tracks.classes[recent][None, :]
        )
        instance, track = free[pair_free], recent[pair_recent]
        if len(instance):
            wanted, where = np.unique(track, return_inverse=True)
            prolonged = shapely.buffer(
                np.array(
                    [
                        shapely.LineString(_extended(scene.coords(tracks.line[t]), reach))
                        for t in wanted.tolist()
                    ],
                    object,
                ),
                TOLERANCE_M,
            )
            overlap = shapely.length(shapely.intersection(lines[instance], prolonged[where]))
            shorter = np.minimum(lengths[instance], scene.kept_lengths[tracks.line[track]])
            _assign(ids, taken, instance, track, overlap, shorter)
    new = ids < 0
    ids[new] = len(tracks) + np.arange(int(new.sum()))
    tracks.update(ids, first, frame)
    return ids


def scene_track_ids(samples: Sequence[MapSample], world_lines: WorldLines) -> list[np.ndarray]:
    """int64 ids per sample (one scene, in time order), aligned with each sample's instances."""
    scene = _SceneLines.of(samples, world_lines)
    if scene is None:
        return [np.zeros(0, np.int64) for _ in samples]
    tracks = _Tracks(scene)
    result = []
    for frame, sample in enumerate(samples):
        reach = REACH_MARGIN_M
        if frame:
            step = sample.ego2global[:2, 3] - samples[frame - 1].ego2global[:2, 3]
            reach += float(np.hypot(step[0], step[1]))
        result.append(_frame_ids(tracks, frame, reach))
    return result


def with_track_ids(
    results: Sequence[MapSample | Discard], world_lines: WorldLines
) -> list[MapSample | Discard]:
    """A scene's converter results (samples and discards, in time order) with every sample's
    `instance_track_id` set; discards pass through."""
    samples = [r for r in results if isinstance(r, MapSample)]
    ids = iter(scene_track_ids(samples, world_lines))
    return [
        replace(r, instance_track_id=next(ids)) if isinstance(r, MapSample) else r for r in results
    ]
