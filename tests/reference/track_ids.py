"""Literal copy of the track-id algorithm as it was before it was sped up (docs/tracks.md,
"The rule"): per frame, every pair of boxes is tested, the buffers and intersections are one
shapely call each, the open ids' bounds grow by concatenation. Kept to check that the faster
`mapdata.converters.track_ids.scene_track_ids` gives exactly the same ids."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import shapely

from mapdata.converters.track_ids import (
    MIN_OVERLAP_M,
    MIN_OVERLAP_SHARE,
    QUANTUM_M,
    REACH_MARGIN_M,
    TOLERANCE_M,
    WorldLines,
)
from mapdata.types import MapSample

Lines = Callable[[MapSample], list[np.ndarray]]  # a sample's world lines, one array per line


def lines_of(world_lines: WorldLines) -> Lines:
    """The per-line world lines the old algorithm takes, from the vertices of a sample's
    lines in one array (`mapdata.converters.track_ids.WorldLines`)."""

    def lines(sample: MapSample) -> list[np.ndarray]:
        ends = np.cumsum([len(line) for line in sample.instance_polyline])
        return np.split(world_lines(sample), ends[:-1]) if len(ends) else []

    return lines


def reference_se3_world_lines(sample: MapSample) -> list[np.ndarray]:
    """World xy of a sample's polylines for GT moved with the full SE(3) ego pose (AV2)."""
    pose = np.asarray(sample.ego2global, np.float64)
    result = []
    for line in sample.instance_polyline:
        p = line.astype(np.float64)
        x = p[:, 0] * pose[0, 0] + p[:, 1] * pose[0, 1] + p[:, 2] * pose[0, 2] + pose[0, 3]
        y = p[:, 0] * pose[1, 0] + p[:, 1] * pose[1, 1] + p[:, 2] * pose[1, 2] + pose[1, 3]
        result.append(np.stack([x, y], axis=1))
    return result


class _Tracks:
    """The ids opened so far in a scene: class, last world line (coordinates, buffer, length)
    and the frame it was last seen in."""

    def __init__(self) -> None:
        self.classes: list[int] = []
        self.coords: list[np.ndarray] = []
        self.buffers: list[shapely.Geometry] = []
        self.bounds = np.zeros((0, 4))
        self.lengths: list[float] = []
        self.last_frame: list[int] = []

    def __len__(self) -> int:
        return len(self.classes)

    def update(
        self, track: int, class_id: int, coords: np.ndarray, buffer: object, frame: int
    ) -> None:
        bounds = np.asarray(shapely.bounds(buffer))[None]
        length = float(np.hypot(*np.diff(coords, axis=0).T).sum())
        if track == len(self.classes):
            self.classes.append(class_id)
            self.coords.append(coords)
            self.buffers.append(buffer)
            self.lengths.append(length)
            self.last_frame.append(frame)
            self.bounds = np.concatenate([self.bounds, bounds])
        else:
            self.coords[track] = coords
            self.buffers[track] = buffer
            self.lengths[track] = length
            self.last_frame[track] = frame
            self.bounds[track] = bounds[0]


def _boxes_meet(
    tracks: _Tracks, classes: np.ndarray, bounds: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(instance, track) pairs of one class whose boxes meet."""
    if len(tracks) == 0 or len(classes) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    same = classes[:, None] == np.asarray(tracks.classes)[None, :]
    t = tracks.bounds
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
    instance, on ties), one to one, into `ids` and `taken`."""
    needed = np.minimum(MIN_OVERLAP_M, MIN_OVERLAP_SHARE * shorter)
    quanta = np.round(overlap / QUANTUM_M).astype(np.int64)
    keep = (quanta > 0) & (quanta >= np.round(needed / QUANTUM_M))
    instance, track, quanta = instance[keep], track[keep], quanta[keep]
    for k in np.lexsort((instance, track, -quanta)).tolist():
        if ids[instance[k]] < 0 and not taken[track[k]]:
            ids[instance[k]] = track[k]
            taken[track[k]] = True


def _frame_ids(
    tracks: _Tracks, classes: np.ndarray, world: list[np.ndarray], frame: int, reach: float
) -> np.ndarray:
    """One frame's ids; `tracks` updated with the frame's lines. `reach`: how far the ego
    moved since the previous frame, plus `REACH_MARGIN_M`."""
    lines = np.zeros(0, object)
    if world:
        owner = np.repeat(np.arange(len(world)), [len(line) for line in world])
        lines = np.asarray(shapely.linestrings(np.concatenate(world), indices=owner), object)
    buffers = shapely.buffer(lines, TOLERANCE_M)
    lengths = shapely.length(lines)
    ids = np.full(len(lines), -1, np.int64)
    taken = np.zeros(len(tracks), bool)
    # 1. Overlap with the last line seen under each id.
    instance, track = _boxes_meet(tracks, classes, shapely.bounds(lines).reshape(-1, 4))
    if len(instance):
        old = np.asarray(tracks.buffers, dtype=object)[track]
        overlap = shapely.length(shapely.intersection(lines[instance], old))
        shorter = np.minimum(lengths[instance], np.asarray(tracks.lengths)[track])
        _assign(ids, taken, instance, track, overlap, shorter)
    # 2. A piece that slid along its element past its old extent (a short piece cut by the
    # ROI): overlap with the previous frame's unmatched lines prolonged by `reach`.
    free = np.flatnonzero(ids < 0)
    recent = [t for t in range(len(tracks)) if tracks.last_frame[t] == frame - 1 and not taken[t]]
    pairs = [(i, t) for i in free.tolist() for t in recent if tracks.classes[t] == classes[i]]
    if pairs:
        instance, track = (np.array(v, np.int64) for v in zip(*pairs, strict=True))
        prolonged = {t: _extended(tracks.coords[t], reach) for t in set(track.tolist())}
        old = shapely.buffer(
            np.array([shapely.LineString(prolonged[t]) for t in track.tolist()], object),
            TOLERANCE_M,
        )
        overlap = shapely.length(shapely.intersection(lines[instance], old))
        shorter = np.minimum(lengths[instance], np.asarray(tracks.lengths)[track])
        _assign(ids, taken, instance, track, overlap, shorter)
    for i in range(len(lines)):
        if ids[i] < 0:
            ids[i] = len(tracks)
        tracks.update(int(ids[i]), int(classes[i]), world[i], buffers[i], frame)
    return ids


def reference_scene_track_ids(samples: Sequence[MapSample], world_lines: Lines) -> list[np.ndarray]:
    """int64 ids per sample (one scene, in time order), aligned with each sample's instances."""
    tracks = _Tracks()
    result = []
    for frame, sample in enumerate(samples):
        reach = REACH_MARGIN_M
        if frame:
            step = sample.ego2global[:2, 3] - samples[frame - 1].ego2global[:2, 3]
            reach += float(np.hypot(step[0], step[1]))
        classes = np.asarray(sample.instance_class, np.int64)
        result.append(_frame_ids(tracks, classes, world_lines(sample), frame, reach))
    return result
