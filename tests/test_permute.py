"""Permutation-equivalent orderings: hand-computed cases and the properties of docs/gt_rules.md."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.permute import all_ring_shifts, permute, ring_shifts
from mapdata.resample import resample
from mapdata.types import PAD_VALUE
from tests.strategies import polylines, rings

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [0.0, 0.0]])


def square_point(start: int, distance: float) -> np.ndarray:
    """Point at `distance` along SQUARE's perimeter when walking from vertex `start`."""
    corners = SQUARE[:-1]
    edge, rest = divmod(distance, 10.0)
    edge = int(edge) % 4
    a, b = corners[(start + edge) % 4], corners[(start + edge + 1) % 4]
    return a + (b - a) * rest / 10.0


def test_square_ring_maptr_v2_has_four_rotations_at_known_points() -> None:
    orderings, valid = permute([SQUARE], [True], 20, "maptr_v2")
    assert orderings.shape == (1, 19, 20, 2)
    assert valid[0].tolist() == [True] * 4 + [False] * 15
    # np.roll by s starts the ring at vertex -s: starts 0, 3, 2, 1.
    spacing = 40.0 / 19
    for slot, start in enumerate([0, 3, 2, 1]):
        want = np.array([square_point(start, j * spacing) for j in range(20)])
        assert np.allclose(orderings[0, slot], want, atol=1e-5)
    assert np.all(orderings[0, 4:] == PAD_VALUE)


def test_square_ring_full_has_38_orderings_in_both_directions() -> None:
    orderings, valid = permute([SQUARE], [True], 20, "full")
    assert orderings.shape == (1, 38, 20, 2) and valid.all()
    resampled = resample([SQUARE], 20)[0].astype(np.float32)
    assert np.array_equal(orderings[0, 0], resampled)
    # Second half walks the other way round, starting at the same vertex.
    assert np.allclose(orderings[0, 19, 1], resampled[-2])
    assert np.allclose(orderings[0, 19, 0], resampled[0])


def test_open_line_has_forward_and_reverse_only() -> None:
    line = np.array([[0.0, 0.0], [3.0, 4.0]])
    for mode in ("maptr_v2", "full"):
        orderings, valid = permute([line], [False], 5, mode)
        assert valid[0].sum() == 2 and valid[0, :2].all()
        assert np.allclose(orderings[0, 0, :, 0], [0, 0.75, 1.5, 2.25, 3])
        assert np.array_equal(orderings[0, 1], orderings[0, 0, ::-1])


def test_many_vertex_ring_takes_evenly_spaced_rotations_deterministically() -> None:
    shifts = ring_shifts(100, 19)
    assert shifts[0] == 0 and len(shifts) == 19 and len(set(shifts.tolist())) == 19
    assert np.all(np.diff(shifts) >= 5) and np.all(np.diff(shifts) <= 6)
    angles = np.linspace(0, 2 * np.pi, 101)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * 10
    ring[-1] = ring[0]
    first, _ = permute([ring], [True], 20)
    second, _ = permute([ring], [True], 20)
    assert first.tobytes() == second.tobytes()


def test_unknown_mode_and_mismatched_flags() -> None:
    with pytest.raises(ValueError, match="mode"):
        permute([SQUARE], [True], 20, "v4")
    with pytest.raises(ValueError, match="closed flags"):
        permute([SQUARE], [True, False], 20)


def _l1_min_over_orderings(pred: np.ndarray, orderings: np.ndarray) -> float:
    return float(np.abs(orderings - pred[None]).sum(axis=(1, 2)).min())


instances = st.lists(
    st.one_of(polylines().map(lambda p: (p, False)), rings().map(lambda r: (r, True))),
    min_size=1,
    max_size=6,
)


@settings(max_examples=120, deadline=None)
@given(instances, st.integers(2, 25), st.sampled_from(["maptr_v2", "full"]))
def test_ordering_properties(items: list, num_points: int, mode: str) -> None:
    lines = [p for p, _ in items]
    closed = [c for _, c in items]
    orderings, valid = permute(lines, closed, num_points, mode)
    slots = max(2, (num_points - 1) * (2 if mode == "full" else 1))
    assert orderings.shape == (len(lines), slots, num_points, 2)
    assert valid.shape == (len(lines), slots)
    identity = resample(lines, num_points).astype(np.float32)
    assert np.array_equal(orderings[:, 0], identity)  # identity first
    again, again_valid = permute(lines, closed, num_points, mode)
    assert orderings.tobytes() == again.tobytes() and np.array_equal(valid, again_valid)
    for row, is_closed in enumerate(closed):
        if not is_closed:
            assert valid[row].sum() == 2
        if mode == "full" and is_closed:
            ref = np.sort(orderings[row, 0, :-1].view([("x", "f4"), ("y", "f4")]), axis=0)
            for k in range(slots):
                got = np.sort(orderings[row, k, :-1].view([("x", "f4"), ("y", "f4")]), axis=0)
                assert np.array_equal(got, ref)  # same point set
        assert np.all(orderings[row, ~valid[row]] == PAD_VALUE)
        # Every valid ordering, taken as a prediction, is at L1 distance 0 of the GT, and
        # padding never wins the min.
        for k in np.flatnonzero(valid[row]):
            assert _l1_min_over_orderings(orderings[row, k], orderings[row]) == 0.0
        assert (
            np.abs(orderings[row, ~valid[row]] - identity[row][None]).sum(axis=(1, 2)) > 1e4
        ).all()


def _literal_rotation(ring: np.ndarray, shift: int, num_points: int) -> np.ndarray:
    """docs/gt_rules.md read literally: roll the distinct vertices, re-close, resample."""
    rolled = np.roll(ring[:-1], shift, axis=0)
    return resample([np.concatenate([rolled, rolled[:1]])], num_points)[0].astype(np.float32)


@settings(max_examples=80, deadline=None)
@given(st.lists(rings(max_vertices=40), min_size=1, max_size=4), st.integers(2, 25))
def test_maptr_v2_rings_are_the_literal_rotations(ring_list: list, num_points: int) -> None:
    orderings, valid = permute(ring_list, [True] * len(ring_list), num_points, "maptr_v2")
    for row, ring in enumerate(ring_list):
        shifts = ring_shifts(len(ring) - 1, num_points - 1)
        assert valid[row].sum() == len(shifts)
        for slot, shift in enumerate(shifts):
            want = _literal_rotation(ring, int(shift), num_points)
            np.testing.assert_allclose(orderings[row, slot], want, rtol=0, atol=1e-5)


def test_ring_with_repeated_vertices_and_wraps_matches_the_literal_rotations() -> None:
    # Zero-length segments (a vertex repeated) and rotations whose samples wrap past vertex 0.
    ring = np.array([[0, 0], [4, 0], [4, 0], [4, 3], [4, 3], [0, 3], [0, 0]], dtype=np.float64)
    orderings, valid = permute([ring], [True], 7, "maptr_v2")
    assert valid[0].sum() == 6
    for slot, shift in enumerate(ring_shifts(6, 6)):
        want = _literal_rotation(ring, int(shift), 7)
        np.testing.assert_allclose(orderings[0, slot], want, rtol=0, atol=1e-6)


def test_rotations_are_clamped_to_the_roi() -> None:
    ring = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0], [-5.0, -5.0]])
    orderings, valid = permute([ring], [True], 9, "maptr_v2", roi=(-4.0, -3.0, 4.0, 3.0))
    points = orderings[0, valid[0]]
    assert points[..., 0].min() == -4.0 and points[..., 0].max() == 4.0
    assert points[..., 1].min() == -3.0 and points[..., 1].max() == 3.0


@given(st.lists(st.integers(1, 80), max_size=12), st.integers(1, 24))
def test_all_ring_shifts_is_ring_shifts_of_each_ring(counts: list[int], limit: int) -> None:
    ring, slot, shift = all_ring_shifts(np.array(counts, dtype=np.int64), limit)
    for index, count in enumerate(counts):
        mine = ring == index
        assert np.array_equal(shift[mine], ring_shifts(count, limit))
        assert np.array_equal(slot[mine], np.arange(mine.sum()))
