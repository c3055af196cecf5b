"""Top-down pictures of cached samples (`mapdata show`): GT polylines, masks, predictions."""

from mapdata.viz.palette import GT_COLOURS, PRED_COLOURS
from mapdata.viz.render import Predictions, render_sample, save_png
from mapdata.viz.side_by_side import render_side_by_side

__all__ = [
    "GT_COLOURS",
    "PRED_COLOURS",
    "Predictions",
    "render_sample",
    "render_side_by_side",
    "save_png",
]
