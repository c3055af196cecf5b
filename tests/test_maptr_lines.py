"""MapTRInstanceLines against a literal transcription of the baseline's LiDARInstanceLines.

`BaselineLines` below restates the formulas of hustvl/MapTR (branch maptrv2,
`av2_offlinemap_dataset.py` / `nuscenes_offlinemap_dataset.py`) line for line in numpy and
shapely, per instance and per point, with three documented changes: `np.random.choice` of ring
rotations becomes the evenly spaced choice (docs/gt_rules.md), z is clamped only for 3D lines,
and `start_end_points` clamps each column by its own axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString

from mapdata.cache.reader import MapCache
from mapdata.compat import MapTRInstanceLines
from mapdata.compat.maptr import maptr_targets
from tests.maptr_caches import write_av2_cache, write_nuscenes_cache
from tests.strategies import polylines, rings

PROPERTIES = (
    "bbox",
    "start_end_points",
    "fixed_num_sampled_points",
    "fixed_num_sampled_points_ambiguity",
    "fixed_num_sampled_points_torch",
    "shift_fixed_num_sampled_points",
    "shift_fixed_num_sampled_points_v1",
    "shift_fixed_num_sampled_points_v2",
    "shift_fixed_num_sampled_points_v3",
    "shift_fixed_num_sampled_points_v4",
    "shift_fixed_num_sampled_points_torch",
)


def evenly_spaced_choice(count: int, size: int) -> np.ndarray:
    """Replaces the baseline's `np.random.choice(count, size, replace=False)`."""
    return (np.arange(size) * count) // size


class BaselineLines:
    """The baseline's formulas, transcribed (see the module docstring)."""

    def __init__(
        self, instance_list, instance_labels, fixed_num, patch_size, code_size, min_z=-5, max_z=3
    ):
        self.instance_list = instance_list
        self.instance_labels = instance_labels
        self.fixed_num = fixed_num
        self.padding_value = -10000
        self.max_x = patch_size[1] / 2
        self.max_y = patch_size[0] / 2
        self.code_size = code_size
        self.min_z = min_z
        self.max_z = max_z

    def clamp(self, t):
        t[..., 0] = np.clip(t[..., 0], -self.max_x, self.max_x)
        t[..., 1] = np.clip(t[..., 1], -self.max_y, self.max_y)
        if t.shape[-1] == 3:
            t[..., 2] = np.clip(t[..., 2], self.min_z, self.max_z)
        return t

    def sample(self, instance, distances, coords_num):
        return np.array([list(instance.interpolate(d).coords) for d in distances]).reshape(
            -1, coords_num
        )

    def start_end_points(self):
        out = []
        for instance in self.instance_list:
            se_points = []
            se_points.extend(instance.coords[0])
            se_points.extend(instance.coords[-1])
            out.append(se_points)
        t = np.array(out).astype(np.float32)
        d = t.shape[1] // 2
        t[:, [0, d]] = np.clip(t[:, [0, d]], -self.max_x, self.max_x)
        t[:, [1, d + 1]] = np.clip(t[:, [1, d + 1]], -self.max_y, self.max_y)
        if d == 3:
            t[:, [2, 5]] = np.clip(t[:, [2, 5]], self.min_z, self.max_z)
        return t

    def bbox(self):
        t = np.array([instance.bounds for instance in self.instance_list]).astype(np.float32)
        t[:, 0] = np.clip(t[:, 0], -self.max_x, self.max_x)
        t[:, 1] = np.clip(t[:, 1], -self.max_y, self.max_y)
        t[:, 2] = np.clip(t[:, 2], -self.max_x, self.max_x)
        t[:, 3] = np.clip(t[:, 3], -self.max_y, self.max_y)
        return t

    def fixed_num_sampled_points(self):
        out = []
        for instance in self.instance_list:
            distances = np.linspace(0, instance.length, self.fixed_num)
            out.append(self.sample(instance, distances, 3 if instance.has_z else 2))
        return self.clamp(np.array(out).astype(np.float32))

    def fixed_num_sampled_points_ambiguity(self):
        t = self.fixed_num_sampled_points()
        is_3d = t.shape[-1] == 3 and self.code_size == 3
        t = t if is_3d else t[:, :, :2]
        return t[:, None]

    def fixed_num_sampled_points_torch(self):
        out = []
        for instance in self.instance_list:
            poly_pts = torch.from_numpy(np.array(list(instance.coords)))
            poly_pts = poly_pts.unsqueeze(0).permute(0, 2, 1)
            sampled_pts = torch.nn.functional.interpolate(
                poly_pts, size=(self.fixed_num), mode="linear", align_corners=True
            )
            out.append(sampled_pts.permute(0, 2, 1).squeeze(0))
        return self.clamp(torch.stack(out, dim=0).to(dtype=torch.float32).numpy())

    def v0(self, fixed_num_sampled_points):
        instances = []
        for fixed_num_pts in fixed_num_sampled_points:
            is_poly = np.array_equal(fixed_num_pts[0], fixed_num_pts[-1])
            fixed_num = fixed_num_pts.shape[0]
            shift_pts_list = []
            if is_poly:
                for shift_right_i in range(fixed_num):
                    shift_pts_list.append(np.roll(fixed_num_pts, shift_right_i, 0))
            else:
                shift_pts_list.append(fixed_num_pts)
                shift_pts_list.append(np.flip(fixed_num_pts, 0))
            shift_pts = self.clamp(np.stack(shift_pts_list, axis=0))
            if not is_poly:
                padding = np.full(
                    [fixed_num - shift_pts.shape[0], fixed_num, shift_pts.shape[-1]],
                    self.padding_value,
                )
                shift_pts = np.concatenate([shift_pts, padding], axis=0)
            instances.append(shift_pts)
        return np.stack(instances).astype(np.float32)

    def shift_fixed_num_sampled_points(self):
        return self.v0(self.fixed_num_sampled_points())

    def shift_fixed_num_sampled_points_torch(self):
        return self.v0(self.fixed_num_sampled_points_torch())

    def shift_fixed_num_sampled_points_v1(self, both=False):
        instances = []
        for fixed_num_pts in self.fixed_num_sampled_points():
            is_poly = np.array_equal(fixed_num_pts[0], fixed_num_pts[-1])
            pts_num = fixed_num_pts.shape[0]
            shift_num = pts_num - 1
            shift_pts_list = []
            if is_poly:
                pts_to_shift = fixed_num_pts[:-1, :]
                for shift_right_i in range(shift_num):
                    shift_pts_list.append(np.roll(pts_to_shift, shift_right_i, 0))
                if both:
                    flip_pts_to_shift = np.flip(pts_to_shift, 0)
                    for shift_right_i in range(shift_num):
                        shift_pts_list.append(np.roll(flip_pts_to_shift, shift_right_i, 0))
            else:
                shift_pts_list.append(fixed_num_pts)
                shift_pts_list.append(np.flip(fixed_num_pts, 0))
            shift_pts = np.stack(shift_pts_list, axis=0)
            if is_poly:
                _, _, num_coords = shift_pts.shape
                tmp = np.zeros((shift_pts.shape[0], pts_num, num_coords), np.float32)
                tmp[:, :-1, :] = shift_pts
                tmp[:, -1, :] = shift_pts[:, 0, :]
                shift_pts = tmp
            shift_pts = self.clamp(shift_pts)
            slots = shift_num * (2 if both else 1)
            if not is_poly:
                padding = np.full(
                    [slots - shift_pts.shape[0], pts_num, shift_pts.shape[-1]], self.padding_value
                )
                shift_pts = np.concatenate([shift_pts, padding], axis=0)
            instances.append(shift_pts)
        return np.stack(instances).astype(np.float32)

    def shift_fixed_num_sampled_points_v4(self):
        return self.shift_fixed_num_sampled_points_v1(both=True)

    def rotations(self, instance, pts_to_shift, shift_num, distances, coords_num):
        out = []
        for shift_right_i in range(shift_num):
            shift_pts = np.roll(pts_to_shift, shift_right_i, axis=0)
            pts_to_concat = np.expand_dims(shift_pts[0], axis=0)
            shift_pts = np.concatenate((shift_pts, pts_to_concat), axis=0)
            out.append(self.sample(LineString(shift_pts), distances, coords_num))
        return out

    def shift_fixed_num_sampled_points_v2(self):
        instances = []
        for idx, instance in enumerate(self.instance_list):
            instance_label = self.instance_labels[idx]
            distances = np.linspace(0, instance.length, self.fixed_num)
            poly_pts = np.array(list(instance.coords))
            is_poly = np.equal(poly_pts[0], poly_pts[-1]).all()
            pts_num, coords_num = poly_pts.shape
            shift_num = pts_num - 1
            final_shift_num = self.fixed_num - 1
            shift_pts_list = []
            if instance_label == 3:
                shift_pts_list.append(self.sample(instance, distances, coords_num))
            elif is_poly:
                shift_pts_list += self.rotations(
                    instance, poly_pts[:-1, :], shift_num, distances, coords_num
                )
            else:
                sampled_points = self.sample(instance, distances, coords_num)
                shift_pts_list.append(sampled_points)
                shift_pts_list.append(np.flip(sampled_points, axis=0))
            multi_shifts_pts = np.stack(shift_pts_list, axis=0)
            if multi_shifts_pts.shape[0] > final_shift_num:
                index = evenly_spaced_choice(multi_shifts_pts.shape[0], final_shift_num)
                multi_shifts_pts = multi_shifts_pts[index]
            t = self.clamp(multi_shifts_pts.astype(np.float32))
            if t.shape[0] < final_shift_num:
                padding = np.full(
                    [final_shift_num - t.shape[0], self.fixed_num, t.shape[-1]], self.padding_value
                )
                t = np.concatenate([t, padding], axis=0)
            instances.append(t)
        return np.stack(instances).astype(np.float32)[..., : self.code_size]

    def shift_fixed_num_sampled_points_v3(self):
        instances = []
        for instance in self.instance_list:
            distances = np.linspace(0, instance.length, self.fixed_num)
            poly_pts = np.array(list(instance.coords))
            is_poly = np.equal(poly_pts[0], poly_pts[-1]).all()
            pts_num, coords_num = poly_pts.shape
            shift_num = pts_num - 1
            final_shift_num = self.fixed_num - 1
            shift_pts_list = []
            if is_poly:
                pts_to_shift = poly_pts[:-1, :]
                shift_pts_list += self.rotations(
                    instance, pts_to_shift, shift_num, distances, coords_num
                )
                flip_pts_to_shift = np.flip(pts_to_shift, axis=0)
                shift_pts_list += self.rotations(
                    instance, flip_pts_to_shift, shift_num, distances, coords_num
                )
            else:
                sampled_points = self.sample(instance, distances, coords_num)
                shift_pts_list.append(sampled_points)
                shift_pts_list.append(np.flip(sampled_points, axis=0))
            multi_shifts_pts = np.stack(shift_pts_list, axis=0)
            if multi_shifts_pts.shape[0] > 2 * final_shift_num:
                index = evenly_spaced_choice(shift_num, final_shift_num)
                multi_shifts_pts = np.concatenate(
                    (multi_shifts_pts[index], multi_shifts_pts[index + shift_num]), axis=0
                )
            t = self.clamp(multi_shifts_pts.astype(np.float32))
            if t.shape[0] < 2 * final_shift_num:
                padding = np.full(
                    [final_shift_num * 2 - t.shape[0], self.fixed_num, t.shape[-1]],
                    self.padding_value,
                )
                t = np.concatenate([t, padding], axis=0)
            instances.append(t)
        return np.stack(instances).astype(np.float32)


@st.composite
def instance_sets(draw: st.DrawFn, dim: int):
    """Lines and rings (some crossing the patch edge, some with more vertices than
    fixed_num - 1), labels 0..3 (3 = centerline), a fixed_num."""
    count = draw(st.integers(1, 6))
    lines, labels = [], []
    for _ in range(count):
        if draw(st.booleans()):
            vertices = draw(polylines(max_vertices=12, dim=dim))
        else:
            ring = draw(rings(max_vertices=30))
            if dim == 3:
                heights = np.array(
                    draw(st.lists(st.floats(-8, 8), min_size=len(ring) - 1, max_size=len(ring) - 1))
                )
                ring = np.column_stack([ring, np.append(heights, heights[0])])
            vertices = ring
        lines.append(LineString(vertices))
        labels.append(draw(st.integers(0, 3)))
    return lines, labels, draw(st.integers(3, 21))


def assert_same(ours: MapTRInstanceLines, reference: BaselineLines) -> None:
    for name in PROPERTIES:
        got = getattr(ours, name)
        want = getattr(reference, name)()
        assert isinstance(got, torch.Tensor) and got.dtype == torch.float32, name
        assert tuple(got.shape) == want.shape, (name, tuple(got.shape), want.shape)
        np.testing.assert_array_equal(got.numpy(), want, err_msg=name)


@pytest.mark.parametrize("dim", [2, 3])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_property_equals_the_baseline_formulas(dim: int, data: st.DataObject) -> None:
    lines, labels, fixed_num = data.draw(instance_sets(dim))
    code_size = data.draw(st.sampled_from([2, 3])) if dim == 3 else 2
    patch_size = data.draw(st.sampled_from([(60.0, 30.0), (30.0, 60.0)]))
    ours = MapTRInstanceLines(
        lines, labels, fixed_num=fixed_num, patch_size=patch_size, code_size=code_size
    )
    assert_same(ours, BaselineLines(lines, labels, fixed_num, patch_size, code_size))


def test_shapes_of_a_hand_example() -> None:
    square = LineString([(0, 0), (2, 0), (2, 2), (0, 2), (0, 0)])
    lines = MapTRInstanceLines(
        [LineString([(0, 0), (20, 0)]), square], [0, 1], fixed_num=20, patch_size=(60.0, 30.0)
    )
    assert lines.max_x == 15.0 and lines.max_y == 30.0
    assert lines.bbox.tolist() == [[0.0, 0.0, 15.0, 0.0], [0.0, 0.0, 2.0, 2.0]]  # x clamped
    v2 = lines.shift_fixed_num_sampled_points_v2
    assert v2.shape == (2, 19, 20, 2)
    assert (v2[0, 2:] == -10000).all() and (v2[1, 4:] == -10000).all()
    assert v2[1, 1, 0].tolist() == [0.0, 2.0]  # np.roll by 1 starts at the last vertex
    assert lines.shift_fixed_num_sampled_points.shape == (2, 20, 20, 2)
    assert lines.shift_fixed_num_sampled_points_v3.shape == (2, 38, 20, 2)


def test_many_ring_vertices_give_evenly_spaced_rotations_run_to_run() -> None:
    angles = np.linspace(0, 2 * np.pi, 41)[:-1]
    ring = np.column_stack([5 * np.cos(angles), 5 * np.sin(angles)])
    line = LineString(np.vstack([ring, ring[:1]]))
    first = MapTRInstanceLines([line], [1], fixed_num=20, patch_size=(60, 30))
    v2 = first.shift_fixed_num_sampled_points_v2
    # 40 rotations, 19 kept: shifts k * 40 // 19 = 0, 2, 4, ..., 18, 21, ..., identity first.
    starts = v2[0, :, 0].numpy().astype(np.float64)
    np.testing.assert_allclose(
        starts, np.array([np.roll(ring, k * 40 // 19, axis=0)[0] for k in range(19)]), atol=1e-5
    )
    again = MapTRInstanceLines([line], [1], fixed_num=20, patch_size=(60, 30))
    assert torch.equal(v2, again.shift_fixed_num_sampled_points_v2)


def test_reassigned_lists_are_seen_and_bad_input_is_named() -> None:
    lines = MapTRInstanceLines(
        [LineString([(0, 0), (1, 0)])], [0], fixed_num=5, patch_size=(60, 30)
    )
    # MapTRv2's one-to-many branch repeats both lists in place of the originals.
    lines.instance_list = lines.instance_list * 3
    lines.instance_labels = lines.instance_labels * 3
    assert lines.shift_fixed_num_sampled_points_v2.shape == (3, 4, 5, 2)
    mixed = MapTRInstanceLines(
        [LineString([(0, 0), (1, 0)]), LineString([(0, 0, 0), (1, 0, 0)])],
        [0, 0],
        fixed_num=5,
        patch_size=(60, 30),
    )
    with pytest.raises(ValueError, match="instance 1"):
        _ = mixed.bbox
    with pytest.raises(ValueError, match="fixed_num"):
        _ = MapTRInstanceLines(
            [LineString([(0, 0), (1, 0)])], [0], patch_size=(60, 30)
        ).fixed_num_sampled_points
    with pytest.raises(ValueError, match="patch_size"):
        MapTRInstanceLines([], [])


def test_empty_instance_list_gives_empty_tensors() -> None:
    empty = MapTRInstanceLines([], [], fixed_num=20, patch_size=(30, 60), code_size=3)
    assert empty.shift_fixed_num_sampled_points_v2.shape == (0, 19, 20, 3)
    assert empty.fixed_num_sampled_points.shape == (0, 20, 3) and empty.bbox.shape == (0, 4)


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("maptr_lines")
    return {"nuscenes": write_nuscenes_cache(root), "av2": write_av2_cache(root)}


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_from_cached_sample_equals_the_adapter_orderings(
    caches: dict[str, Path], dataset: str
) -> None:
    cache = MapCache(caches[dataset])
    compared = 0
    for sample in cache:
        if not sample.num_instances:
            continue
        lines = MapTRInstanceLines.from_sample(sample, cache.config)
        targets = maptr_targets(sample, cache.config)
        assert lines.instance_labels == targets.labels.tolist()
        v2 = lines.shift_fixed_num_sampled_points_v2
        assert v2.shape == targets.orderings.shape
        # Our resampling of the float32 cached vertices against shapely's: ~1e-6 m apart.
        np.testing.assert_allclose(v2.numpy(), targets.orderings.numpy(), atol=2e-5, rtol=0)
        assert lines.fixed_num_sampled_points.shape[-1] == (3 if dataset == "av2" else 2)
        compared += sample.num_instances
    assert compared > 20
