"""`mapdata show --tracks`: consecutive frames of a scene side by side, each element coloured by
its track id (the same id, the same colour and label in every panel)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mapdata.cache.reader import MapCache
from mapdata.errors import InputError
from mapdata.types import ALL_CLASS_NAMES, GTConfig, MapSample
from mapdata.viz import draw
from mapdata.viz.layout import MARGIN, ROW_HEIGHT, fitting_font_scale, make_layout
from mapdata.viz.palette import BACKGROUND, INK, Colour
from mapdata.viz.render import (
    HEADER_FONT,
    _draw_ego,
    _draw_frame,
    _draw_grid,
    line_thickness,
)

# Well separated colours for the ids of a picture (the k-th smallest id shown gets colour
# k % len, so up to 14 ids never share one); none is the background.
TRACK_COLOURS: tuple[Colour, ...] = (
    (230, 25, 75),
    (60, 180, 75),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 200, 200),
    (240, 50, 230),
    (150, 150, 20),
    (0, 128, 128),
    (170, 110, 40),
    (128, 0, 0),
    (0, 0, 128),
    (128, 128, 0),
    (100, 100, 100),
)
ID_FONT = 0.4
DEFAULT_FRAMES = 3


def scene_window(
    cache_dir: str | Path, index: int, frames: int
) -> tuple[list[MapSample], GTConfig]:
    """The sample at row `index` (negative counts from the end) and the next `frames - 1`
    samples of its scene in time order (fewer at the scene's end). InputError when the index is
    out of range or the samples have no track ids (a cache written before they were
    recorded)."""
    cache = MapCache(cache_dir)
    if not -len(cache) <= index < len(cache):
        raise InputError(
            cache_dir, f"index {index}", f"out of range for a cache of {len(cache)} samples"
        )
    first = cache[index]
    table = cache.read_columns(["sample_id", "scene_id", "timestamp_ns"])
    rows = zip(
        table.column("sample_id").to_pylist(),
        table.column("scene_id").to_pylist(),
        table.column("timestamp_ns").to_pylist(),
        strict=True,
    )
    later = sorted(
        (stamp, sample_id)
        for sample_id, scene, stamp in rows
        if scene == first.scene_id and (stamp, sample_id) >= (first.timestamp_ns, first.sample_id)
    )
    samples = [cache.get(sample_id) for _, sample_id in later[:frames]]
    for sample in samples:
        if sample.instance_track_id is None:
            raise InputError(
                cache_dir,
                sample.sample_id,
                "no instance_track_id (the cache was written before track ids were "
                "recorded); rebuild it with --overwrite to show --tracks",
            )
    return samples, cache.config


def track_colours(samples: Sequence[MapSample]) -> dict[int, Colour]:
    """The colour of every id the samples show: by rank among them, so a picture of at most
    len(TRACK_COLOURS) ids gives each its own."""
    ids = sorted(
        {int(t) for s in samples if s.instance_track_id is not None for t in s.instance_track_id}
    )
    return {track: TRACK_COLOURS[k % len(TRACK_COLOURS)] for k, track in enumerate(ids)}


def render_tracks(samples: Sequence[MapSample], config: GTConfig, scale: int) -> np.ndarray:
    """RGB uint8 picture: one panel per sample, left to right, lines in their id's colour with
    the id written at the line's first vertex; header: sample id, frame offset, id count."""
    layout = make_layout(config, scale, 0)
    colour = track_colours(samples)
    panels = []
    for offset, sample in enumerate(samples):
        image = np.full((layout.height, layout.width, 3), BACKGROUND, dtype=np.uint8)
        _draw_grid(image, layout)
        _draw_frame(image, layout)
        _draw_ego(image, layout)
        assert sample.instance_track_id is not None
        ids = sample.instance_track_id.tolist()
        lines = [layout.to_image(np.asarray(p)[:, :2]) for p in sample.instance_polyline]
        for pixels, track in zip(lines, ids, strict=True):
            draw.polyline(image, pixels, colour[track], line_thickness(scale))
        for pixels, track, class_id in zip(lines, ids, sample.instance_class.tolist(), strict=True):
            u, v = (round(c) for c in pixels[0])
            draw.disc(image, pixels[0], max(3.0, 0.6 * scale), colour[track], INK)
            label = f"{track} {ALL_CLASS_NAMES[class_id][:3]}"
            draw.text(image, label, (u + 6, v - 4), colour[track], ID_FONT)
        header = [
            sample.sample_id,
            f"t+{offset} | scene {sample.scene_id} | {sample.num_instances} instances, "
            f"ids {', '.join(str(i) for i in sorted(ids)) or 'none'}",
        ]
        for row, message in enumerate(header):
            font_scale = fitting_font_scale(message, layout.width - 2 * MARGIN, HEADER_FONT)
            draw.text(image, message, (MARGIN, MARGIN + row * ROW_HEIGHT + 12), INK, font_scale)
        panels.append(image)
    return np.concatenate(panels, axis=1)
