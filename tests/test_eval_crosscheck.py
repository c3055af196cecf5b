"""Hypothesis cross-check: the fast evaluator equals the literal reference on random scenes.

Scenes put predictions near GT (noisy copies, sometimes exact copies or exact offsets on a
grid, so CDs land on both sides of the thresholds and sometimes exactly on them), plus random
lines, random classes and scores with ties. AP must agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.eval import evaluate
from tests.reference.eval import reference_evaluate

grid = st.integers(-16, 16).map(lambda v: v * 0.5)
jitter = st.floats(-1.5, 1.5, allow_nan=False, width=64)


@st.composite
def gt_line(draw: st.DrawFn) -> np.ndarray:
    count = draw(st.integers(2, 5))
    return np.array([[draw(grid), draw(grid)] for _ in range(count)])


@st.composite
def pred_line(draw: st.DrawFn, gt_lines: list[np.ndarray]) -> np.ndarray:
    kind = draw(st.sampled_from(["copy", "offset", "noisy", "random"]))
    if kind == "random" or not gt_lines:
        return draw(gt_line())
    base = draw(st.sampled_from(gt_lines))
    if kind == "copy":
        return base[::-1].copy() if draw(st.booleans()) else base.copy()
    if kind == "offset":
        return base + np.array([draw(grid), draw(grid)]) * 0.5
    noise = np.array([[draw(jitter), draw(jitter)] for _ in range(len(base))])
    return base + noise


@st.composite
def scenes(draw: st.DrawFn) -> tuple[dict, dict]:
    gt, pred = {}, {}
    for frame in range(draw(st.integers(1, 3))):
        sample_id = f"sample-{draw(st.integers(0, 99)):02d}-{frame}"
        lines = draw(st.lists(gt_line(), max_size=5))
        classes = np.array(
            draw(st.lists(st.integers(0, 2), min_size=len(lines), max_size=len(lines))), np.int64
        )
        gt[sample_id] = (classes, lines)
        if draw(st.booleans()) or not lines:
            predicted = draw(st.lists(pred_line(lines), max_size=7))
            count = len(predicted)
            pred_classes = draw(st.lists(st.integers(0, 2), min_size=count, max_size=count))
            scores = draw(
                st.lists(
                    st.sampled_from([0.1, 0.5, 0.7, 0.9]) | st.floats(0, 1),
                    min_size=count,
                    max_size=count,
                )
            )
            pred[sample_id] = (np.array(pred_classes, np.int64), np.array(scores), predicted)
    return gt, pred


@pytest.mark.slow
@settings(max_examples=120, deadline=None, derandomize=True)
@given(scenes())
def test_fast_path_equals_reference(scene: tuple[dict, dict]) -> None:
    gt, pred = scene
    fast = evaluate(gt, pred)
    reference = reference_evaluate(gt, pred)
    for name, per_threshold in reference["ap"].items():
        for key, value in per_threshold.items():
            assert abs(fast.ap[name][float(key)] - value) <= 1e-9, (name, key)
    assert abs(fast.mAP_1 - reference["mAP_1"]) <= 1e-9
    assert abs(fast.mAP_2 - reference["mAP_2"]) <= 1e-9
