"""One picture per city of a split set: training tracks and evaluation tracks in two colours,
evaluation samples that a training frame saw (inside a training sample's ROI) highlighted,
and a scale bar. Drawn with matplotlib (Agg), imported only here."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mapdata.splits.tracks import Track

TRAIN_COLOUR = "#1e64eb"
EVAL_COLOUR = "#ff8c00"
LEAK_COLOUR = "#d01c1c"


def _scale_bar_m(extent_m: float) -> float:
    """A round length (1, 2 or 5 × 10^k m) near a fifth of the picture's width."""
    target = max(extent_m / 5, 1.0)
    power = 10 ** math.floor(math.log10(target))
    return max(step * power for step in (1, 2, 5) if step * power <= target)


def draw_city(
    city: str,
    train: Sequence[Track],
    evaluation: Mapping[str, Sequence[Track]],
    leaking: Mapping[str, np.ndarray],
    title: str,
    out: Path,
) -> Path:
    """Write `out` (PNG): this city's training tracks, each evaluation split's tracks, and
    the evaluation samples flagged in `leaking` (scene -> bool [N])."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.style.context("default"):  # the same picture whatever else set a style
        return _draw(plt, city, train, evaluation, leaking, title, out)


def _draw(
    plt: object,
    city: str,
    train: Sequence[Track],
    evaluation: Mapping[str, Sequence[Track]],
    leaking: Mapping[str, np.ndarray],
    title: str,
    out: Path,
) -> Path:
    figure, axes = plt.subplots(figsize=(8, 8), dpi=110)
    for track in train:
        axes.plot(*track.xy.T, color=TRAIN_COLOUR, linewidth=2.5, alpha=0.8, solid_capstyle="round")
        axes.plot(*track.xy[0], "o", color=TRAIN_COLOUR, markersize=3)
    for tracks in evaluation.values():
        for track in tracks:
            axes.plot(
                *track.xy.T, color=EVAL_COLOUR, linewidth=2.5, alpha=0.9, solid_capstyle="round"
            )
            axes.plot(*track.xy[0], "o", color=EVAL_COLOUR, markersize=3)
            flags = leaking.get(track.scene)
            if flags is not None and flags.any():
                axes.scatter(*track.xy[flags].T, s=8, color=LEAK_COLOUR, zorder=3)
    axes.plot([], [], color=TRAIN_COLOUR, label=f"train ({len(train)})")
    names = ", ".join(f"{name} ({len(tracks)})" for name, tracks in evaluation.items())
    axes.plot([], [], color=EVAL_COLOUR, label=names or "evaluation (0)")
    axes.scatter([], [], s=12, color=LEAK_COLOUR, label="evaluation sample inside a training ROI")
    points = [t.xy for t in train] + [t.xy for ts in evaluation.values() for t in ts]
    xy = np.concatenate(points) if points else np.zeros((1, 2))
    (x_min, y_min), (x_max, y_max) = xy.min(axis=0), xy.max(axis=0)
    half = max(x_max - x_min, y_max - y_min, 100.0) / 2 * 1.08
    centre_x, centre_y = (x_min + x_max) / 2, (y_min + y_max) / 2
    band = 0.12 * half  # a free band at the bottom holds the scale bar
    axes.set_xlim(centre_x - half - band / 2, centre_x + half + band / 2)
    axes.set_ylim(centre_y - half - band, centre_y + half)
    axes.set_aspect("equal", adjustable="box")
    axes.set_title(f"{city}: {title}")
    axes.set_xlabel("x (m, city frame)")
    axes.set_ylabel("y (m, city frame)")
    axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=8)
    x_lo, x_hi = axes.get_xlim()
    bar = _scale_bar_m(x_hi - x_lo)
    x0, y0 = x_lo + 0.04 * (x_hi - x_lo), centre_y - half - 0.6 * band
    axes.plot([x0, x0 + bar], [y0, y0], color="black", linewidth=3)
    axes.text(x0 + bar / 2, y0 + 0.15 * band, f"{bar:g} m", ha="center", va="bottom", fontsize=9)
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out)
    plt.close(figure)
    return out
