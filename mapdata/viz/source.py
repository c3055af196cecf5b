"""`mapdata show` as library calls: one sample of a cache and its predictions, to a PNG."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from mapdata.cache.reader import MapCache
from mapdata.errors import InputError
from mapdata.eval import read_predictions
from mapdata.types import GTConfig, MapSample
from mapdata.viz.render import (
    DEFAULT_SCALE,
    DEFAULT_SCORE_THRESHOLD,
    Predictions,
    render_sample,
    save_png,
)
from mapdata.viz.side_by_side import render_side_by_side


def load_sample(
    cache_dir: str | Path, *, sample_id: str | None = None, index: int | None = None
) -> tuple[MapSample, GTConfig]:
    """The sample with this id, or at this row index (negative counts from the end; the first
    sample when neither is given), with its mask, and the cache's config. InputError names the
    cache and the sample id or index when there is no such sample."""
    if sample_id is not None and index is not None:
        raise ValueError("give a sample id or an index, not both")
    cache = MapCache(cache_dir, with_mask=True)
    if sample_id is not None:
        if sample_id not in cache:
            raise InputError(cache_dir, sample_id, f"no such sample in this cache of {len(cache)}")
        return cache.get(sample_id), cache.config
    position = 0 if index is None else index
    if not -len(cache) <= position < len(cache):
        raise InputError(
            cache_dir, f"index {position}", f"out of range for a cache of {len(cache)} samples"
        )
    return cache[position], cache.config


def load_predictions(path: str | Path, sample_id: str) -> Predictions | None:
    """This sample's predictions from a predictions file (docs/design.md), None when the file has
    no row for it. The file is validated as the evaluator validates it."""
    return read_predictions(path).get(sample_id)


def png_name(sample_id: str) -> str:
    """A file name for a sample's picture: characters outside [A-Za-z0-9._-] become '_'
    (an AV2 id "log/timestamp" gives "log_timestamp.png")."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", sample_id).strip(".") + ".png"


@dataclass(frozen=True)
class Shown:
    """What `show_sample` wrote: the PNG, the sample, and whether predictions were asked for
    but the file had no row for the sample (drawn without them)."""

    path: Path
    sample_id: str
    predictions_missing: bool


def show_sample(
    cache_dir: str | Path,
    out: str | Path | None = None,
    *,
    sample_id: str | None = None,
    index: int | None = None,
    predictions_path: str | Path | None = None,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    scale: int = DEFAULT_SCALE,
    show_mask: bool = True,
    side_by_side: bool = False,
) -> Shown:
    """Load one sample (and its predictions), render it, write the PNG (default
    `<sanitized sample id>.png` in the current directory): `mapdata show` as a function.
    `side_by_side` draws the GT and the predictions in two panels with metre axes."""
    if side_by_side and predictions_path is None:
        raise ValueError("a side-by-side picture needs a predictions file")
    sample, config = load_sample(cache_dir, sample_id=sample_id, index=index)
    predictions = None
    if predictions_path is not None:
        predictions = load_predictions(predictions_path, sample.sample_id)
    if side_by_side:
        image = render_side_by_side(
            sample,
            config,
            predictions,
            scale=scale,
            score_threshold=score_threshold,
            show_mask=show_mask,
        )
    else:
        image = render_sample(
            sample,
            config,
            predictions=predictions,
            scale=scale,
            score_threshold=score_threshold,
            show_mask=show_mask,
        )
    path = save_png(image, Path(png_name(sample.sample_id)) if out is None else Path(out))
    return Shown(path, sample.sample_id, predictions_path is not None and predictions is None)
