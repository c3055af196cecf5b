"""Checks of the literal Chamfer-AP reference (tests/reference/eval.py), by hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from tests.reference.eval import reference_average_precision, reference_chamfer, reference_resample


def test_reference_resample_spacing_and_endpoints() -> None:
    points = reference_resample(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]]), 7)
    expected = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3]], float)
    np.testing.assert_allclose(points, expected, atol=1e-12)


def test_reference_chamfer_parallel_and_asymmetric() -> None:
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert reference_chamfer(a, a + np.array([0.0, 0.7])) == pytest.approx(0.7)
    # b has an extra far point: a->b mins are 0, 0; b->a mins are 0, 0, 3 -> (0 + 1) / 2.
    b = np.array([[0.0, 0.0], [1.0, 0.0], [4.0, 0.0]])
    assert reference_chamfer(a, b) == pytest.approx(0.5)


def test_reference_average_precision_by_hand() -> None:
    # Ranking TP, FP, TP with 4 GT: recall 1/4, 1/4, 2/4; precision 1, 1/2, 2/3.
    # Monotone precision at the recall steps: 1 (0 -> 1/4), 2/3 (1/4 -> 1/2).
    assert reference_average_precision([True, False, True], 4) == pytest.approx(
        0.25 * 1.0 + 0.25 * (2 / 3)
    )
    assert reference_average_precision([], 3) == 0.0
    assert reference_average_precision([True, True], 2) == pytest.approx(1.0)
