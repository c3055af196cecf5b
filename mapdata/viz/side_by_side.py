"""GT and predictions of one sample in two panels side by side, on the same metre axes.

One picture per panel with everything drawn over everything gets unreadable once a model
predicts more than a few lines; two panels of the same size and axes compare at a glance.
"""

from __future__ import annotations

import numpy as np

from mapdata.types import GTConfig, MapSample
from mapdata.viz import draw
from mapdata.viz.layout import MARGIN, ROW_HEIGHT
from mapdata.viz.palette import BACKGROUND, INK
from mapdata.viz.render import (
    DEFAULT_SCALE,
    DEFAULT_SCORE_THRESHOLD,
    Predictions,
    render_sample,
)

TITLE_FONT = 0.6
TITLE_HEIGHT = ROW_HEIGHT + MARGIN  # px above each panel
GAP = 16  # px between the panels


def render_side_by_side(
    sample: MapSample,
    config: GTConfig,
    predictions: Predictions | None,
    *,
    scale: int = DEFAULT_SCALE,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    show_mask: bool = True,
) -> np.ndarray:
    """RGB uint8 picture: the GT (left, with the mask tint unless `show_mask` is False) and the
    predictions scoring at least `score_threshold` (right, GT not drawn), both with metre axes."""
    gt = render_sample(sample, config, scale=scale, show_mask=show_mask, axes=True)
    pred = render_sample(
        sample,
        config,
        predictions=predictions,
        scale=scale,
        score_threshold=score_threshold,
        show_mask=False,
        show_gt=False,
        axes=True,
    )
    height = TITLE_HEIGHT + max(gt.shape[0], pred.shape[0])
    image = np.full((height, gt.shape[1] + GAP + pred.shape[1], 3), BACKGROUND, np.uint8)
    image[TITLE_HEIGHT : TITLE_HEIGHT + gt.shape[0], : gt.shape[1]] = gt
    image[TITLE_HEIGHT : TITLE_HEIGHT + pred.shape[0], gt.shape[1] + GAP :] = pred
    baseline = MARGIN + ROW_HEIGHT - 4
    draw.text(image, "ground truth", (MARGIN, baseline), INK, TITLE_FONT)
    title = f"predictions, score >= {score_threshold:.2f}"
    draw.text(image, title, (gt.shape[1] + GAP + MARGIN, baseline), INK, TITLE_FONT)
    return image
