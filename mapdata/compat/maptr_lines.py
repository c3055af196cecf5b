"""MapTR's GT object (`LiDARInstanceLines`) without mmcv or mmdet, from LineStrings or a cache.

MapTR-family heads, assigners and losses read their ground truth from one object per sample
(`gt_bboxes_3d`): `bbox`, `fixed_num_sampled_points`, the `shift_fixed_num_sampled_points*`
orderings, ... . `MapTRInstanceLines` has the same attributes and properties, with the same
dtypes (float32 CPU tensors), shapes and axes, written from the documented behaviour of the
public hustvl/MapTR `maptrv2` code (its AV2 variant's constructor, which is a superset of the
nuScenes one). Differences, all deliberate (docs/maptr.md):

- ring rotations are deterministic: where the baseline draws `fixed_num - 1` of a ring's
  rotations at random (`_v2`, `_v3`), we keep evenly spaced ones, identity first
  (`mapdata.permute.ring_shifts`, docs/gt_rules.md, "Permutation-equivalent GT");
- 2D and 3D lines alike: z is clamped to [min_z, max_z] only when the lines have z (the AV2
  variant always clamps column 2, the nuScenes one never);
- `start_end_points` of 3D lines clamps x, y and z columns by their own bounds (the baseline
  clamps columns 0-3 as x, y, x, y whatever the dimension);
- `fixed_num_sampled_points_ambiguity` keeps z when the lines have it and code_size is 3 (the
  AV2 baseline reads an undefined `is_3d` there);
- an empty instance list gives empty tensors instead of failing an assertion.
Properties are recomputed on each access from `instance_list` and `instance_labels`, so code
that reassigns them (MapTRv2's one-to-many branch repeats both lists) sees the change.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
import torch
from shapely.geometry import LineString

from mapdata.compat.maptr import maptr_layout
from mapdata.permute import ring_shifts
from mapdata.types import GTConfig, MapSample

# MapTR's label of the optional centerline class: `_v2` keeps only its forward ordering.
CENTERLINE_LABEL = 3


class MapTRInstanceLines:
    """Map instances in MapTR's axes, as MapTR's heads read them (see the module docstring).

    `patch_size` is (patch_h, patch_w) = (y extent, x extent) in metres; x is clamped to
    ±patch_w / 2 and y to ±patch_h / 2. `sample_dist`, `num_samples` and `padding` are kept
    for compatibility; like the baseline, no property uses them.
    """

    def __init__(
        self,
        instance_line_list: list[LineString],
        instance_labels: Sequence[int],
        sample_dist: float = 1,
        num_samples: int = 250,
        padding: bool = False,
        fixed_num: int = -1,
        padding_value: float = -10000,
        patch_size: Sequence[float] | None = None,
        code_size: int = 2,
        min_z: float = -5,
        max_z: float = 3,
    ) -> None:
        if not isinstance(instance_line_list, list):
            raise TypeError(f"instance_line_list must be a list, got {type(instance_line_list)}")
        if patch_size is None:
            raise ValueError("patch_size (patch_h, patch_w) is required")
        self.patch_size = patch_size
        self.max_x = patch_size[1] / 2
        self.max_y = patch_size[0] / 2
        self.sample_dist = sample_dist
        self.num_samples = num_samples
        self.padding = padding
        self.fixed_num = fixed_num
        self.padding_value = padding_value
        self.instance_list = instance_line_list
        self.code_size = code_size
        self.min_z = min_z
        self.max_z = max_z
        self.instance_labels = instance_labels

    @classmethod
    def from_sample(
        cls,
        sample: MapSample,
        config: GTConfig,
        dataset: str | None = None,
        *,
        code_size: int = 2,
        min_z: float = -5,
        max_z: float = 3,
        padding_value: float = -10000,
    ) -> MapTRInstanceLines:
        """A cached sample as MapTR's pipeline builds its GT: instances grouped by class
        (divider, ped_crossing, boundary, our order within a class), in MapTR's axes
        (nuScenes 2D (x right, y forward); AV2 3D (x forward, y left, z up)), patch and
        fixed_num from `config`. Labels are `instance_labels` (ints)."""
        layout = maptr_layout(dataset or sample.dataset, config)
        order = np.argsort(sample.instance_class, kind="stable")
        lines = []
        with_z = layout.profile.maptr_dims == 3
        for row in order:
            vertices = np.asarray(sample.instance_polyline[row], dtype=np.float64)
            xy = layout.from_gt_frame(vertices)
            lines.append(LineString(np.column_stack([xy, vertices[:, 2]]) if with_z else xy))
        return cls(
            lines,
            [int(label) for label in sample.instance_class[order]],
            fixed_num=config.num_points,
            padding_value=padding_value,
            patch_size=layout.patch_size,
            code_size=code_size,
            min_z=min_z,
            max_z=max_z,
        )

    # --- what the heads read ---------------------------------------------------------------

    @property
    def bbox(self) -> torch.Tensor:
        """[N, 4] (x_min, y_min, x_max, y_max) of each line, clamped to the patch."""
        geoms, _ = self._geometry()
        boxes = shapely.bounds(geoms).reshape(-1, 4).astype(np.float32)
        boxes[:, 0::2] = np.clip(boxes[:, 0::2], -self.max_x, self.max_x)
        boxes[:, 1::2] = np.clip(boxes[:, 1::2], -self.max_y, self.max_y)
        return torch.from_numpy(boxes)

    @property
    def start_end_points(self) -> torch.Tensor:
        """[N, 2D] (first vertex, last vertex) of each line, clamped to the patch."""
        geoms, dim = self._geometry()
        coords = [shapely.get_coordinates(g, include_z=dim == 3) for g in geoms]
        ends = np.array([np.concatenate([c[0], c[-1]]) for c in coords], dtype=np.float64)
        ends = ends.reshape(-1, 2 * dim).astype(np.float32)
        halves = ends.reshape(-1, 2, dim)
        self._clamp(halves)
        return torch.from_numpy(halves.reshape(-1, 2 * dim))

    @property
    def fixed_num_sampled_points(self) -> torch.Tensor:
        """[N, fixed_num, D]: each line at fixed_num points equally spaced by arc length."""
        return torch.from_numpy(self._fixed_points())

    @property
    def fixed_num_sampled_points_ambiguity(self) -> torch.Tensor:
        """[N, 1, fixed_num, D'] with D' = 3 only for 3D lines and code_size 3."""
        points = self._fixed_points()
        keep = 3 if points.shape[-1] == 3 and self.code_size == 3 else 2
        return torch.from_numpy(np.ascontiguousarray(points[:, None, :, :keep]))

    @property
    def fixed_num_sampled_points_torch(self) -> torch.Tensor:
        """[N, fixed_num, D]: linear interpolation by vertex index (not arc length), as the
        baseline's `torch.nn.functional.interpolate(..., align_corners=True)`."""
        geoms, dim = self._geometry()
        num = self._num_points()
        sampled = []
        for geom in geoms:
            vertices = torch.from_numpy(shapely.get_coordinates(geom, include_z=dim == 3))
            line = torch.nn.functional.interpolate(
                vertices.T[None], size=num, mode="linear", align_corners=True
            )
            sampled.append(line[0].T.numpy())
        points = np.array(sampled, dtype=np.float32).reshape(-1, num, dim)
        self._clamp(points)
        return torch.from_numpy(points)

    @property
    def shift_fixed_num_sampled_points(self) -> torch.Tensor:
        """v0: [N, fixed_num, fixed_num, D]; a ring (first point == last) gives the fixed_num
        rolls of its sampled points, a line [forward, reversed] then padding."""
        return torch.from_numpy(self._shifts_of_points(self._fixed_points(), "v0"))

    @property
    def shift_fixed_num_sampled_points_v1(self) -> torch.Tensor:
        """v1: [N, fixed_num - 1, fixed_num, D]; a ring gives the rolls of its fixed_num - 1
        distinct sampled points, each re-closed; a line [forward, reversed] then padding."""
        return torch.from_numpy(self._shifts_of_points(self._fixed_points(), "v1"))

    @property
    def shift_fixed_num_sampled_points_v2(self) -> torch.Tensor:
        """v2 (MapTRv2's default): [N, fixed_num - 1, fixed_num, code_size]; a ring gives the
        rotations of its original vertices, each re-closed and resampled (evenly spaced ones
        when there are more than fixed_num - 1), a line [forward, reversed], a centerline
        (label 3) only itself; then padding."""
        orderings = self._shifts_of_vertices(both_directions=False)
        return torch.from_numpy(np.ascontiguousarray(orderings[..., : self.code_size]))

    @property
    def shift_fixed_num_sampled_points_v3(self) -> torch.Tensor:
        """v3: [N, 2 (fixed_num - 1), fixed_num, D]; v2's ring rotations, then the same
        rotations of the reversed ring; a line [forward, reversed]; then padding."""
        return torch.from_numpy(self._shifts_of_vertices(both_directions=True))

    @property
    def shift_fixed_num_sampled_points_v4(self) -> torch.Tensor:
        """v4: [N, 2 (fixed_num - 1), fixed_num, D]; v1's rolls of a ring's sampled points,
        then those of its reverse; a line [forward, reversed]; then padding."""
        return torch.from_numpy(self._shifts_of_points(self._fixed_points(), "v4"))

    @property
    def shift_fixed_num_sampled_points_torch(self) -> torch.Tensor:
        """v0 on `fixed_num_sampled_points_torch`: [N, fixed_num, fixed_num, D]."""
        points = self.fixed_num_sampled_points_torch.numpy()
        return torch.from_numpy(self._shifts_of_points(points, "v0"))

    # --- shared steps ------------------------------------------------------------------------

    def _num_points(self) -> int:
        if self.fixed_num < 3:
            raise ValueError(
                f"fixed_num must be >= 3 for fixed-number points, got {self.fixed_num}"
            )
        return int(self.fixed_num)

    def _geometry(self) -> tuple[np.ndarray, int]:
        """The lines as a shapely array, and their one dimension (2 or 3)."""
        lines = list(self.instance_list)
        for index, line in enumerate(lines):
            if not isinstance(line, LineString) or line.is_empty:
                raise ValueError(f"instance {index}: want a non-empty LineString, got {line!r}")
        geoms = np.array(lines, dtype=object)
        has_z = shapely.has_z(geoms) if len(lines) else np.zeros(0, bool)
        if has_z.any() and not has_z.all():
            first = int(np.flatnonzero(has_z != has_z[0])[0])
            raise ValueError(f"instance {first}: all lines must be 2D or all 3D")
        if not len(lines):
            return geoms, 3 if self.code_size == 3 else 2
        return geoms, 3 if has_z[0] else 2

    def _clamp(self, points: np.ndarray) -> None:
        """Clamp [..., D] float32 points in place: x, y to the patch, z to [min_z, max_z]."""
        np.clip(points[..., 0], -self.max_x, self.max_x, out=points[..., 0])
        np.clip(points[..., 1], -self.max_y, self.max_y, out=points[..., 1])
        if points.shape[-1] == 3:
            np.clip(points[..., 2], self.min_z, self.max_z, out=points[..., 2])

    def _sample(self, geoms: np.ndarray, lengths: np.ndarray, dim: int) -> np.ndarray:
        """float64 [M, fixed_num, D]: each geometry at `np.linspace(0, length, fixed_num)`,
        `length` given per geometry (the baseline measures rotated rings by the original)."""
        num = self._num_points()
        if not len(geoms):
            return np.zeros((0, num, dim))
        distances = np.linspace(0.0, np.asarray(lengths, np.float64), num, axis=1)
        points = shapely.line_interpolate_point(np.repeat(geoms, num), distances.ravel())
        return shapely.get_coordinates(points, include_z=dim == 3).reshape(-1, num, dim)

    def _fixed_points(self) -> np.ndarray:
        geoms, dim = self._geometry()
        points = self._sample(geoms, shapely.length(geoms), dim).astype(np.float32)
        self._clamp(points)
        return points

    def _padded(self, count: int, slots: int, dim: int) -> np.ndarray:
        return np.full((count, slots, self._num_points(), dim), self.padding_value, np.float32)

    def _shifts_of_points(self, points: np.ndarray, pattern: str) -> np.ndarray:
        """v0 / v1 / v4 orderings of fixed-number points [N, n, D] (already clamped)."""
        count, num, dim = points.shape
        slots = {"v0": num, "v1": num - 1, "v4": 2 * (num - 1)}[pattern]
        out = self._padded(count, slots, dim)
        is_ring = (points[:, 0] == points[:, -1]).all(axis=1)
        lines = np.flatnonzero(~is_ring)
        out[lines, 0] = points[lines]
        out[lines, 1] = points[lines, ::-1]
        rings = points[is_ring]
        if pattern == "v0":
            out[is_ring] = rings[:, _roll_index(num, np.arange(num))]
            return out
        distinct = num - 1
        shifts = np.arange(distinct)
        index = _closed(_roll_index(distinct, shifts))
        rotated = rings[:, :-1][:, index]
        if pattern == "v4":
            reverse = rings[:, :-1][:, ::-1][:, index]
            rotated = np.concatenate([rotated, reverse], axis=1)
        out[is_ring] = rotated
        return out

    def _shifts_of_vertices(self, both_directions: bool) -> np.ndarray:
        """v2 (one direction) / v3 (both) orderings, from the lines' original vertices."""
        geoms, dim = self._geometry()
        num = self._num_points()
        slots = (2 if both_directions else 1) * (num - 1)
        out = self._padded(len(geoms), slots, dim)
        if not len(geoms):
            return out
        lengths = shapely.length(geoms)
        coords = [shapely.get_coordinates(g, include_z=dim == 3) for g in geoms]
        labels = list(self.instance_labels)
        # Every ordering to resample: its instance, its slot, its vertices, and whether it is a
        # line's reversed copy (sampled forward, then flipped, as the baseline does).
        rows, slot_of, pieces, flip = [], [], [], []
        for index, vertices in enumerate(coords):
            centerline = not both_directions and labels[index] == CENTERLINE_LABEL
            if centerline or not (vertices[0] == vertices[-1]).all():
                copies = 1 if centerline else 2
                rows += [index] * copies
                slot_of += list(range(copies))
                pieces += [vertices] * copies
                flip += [False, True][:copies]
                continue
            distinct = vertices[:-1]
            shifts = ring_shifts(len(distinct), num - 1)
            index_rows = _closed(_roll_index(len(distinct), shifts))
            rotations = [distinct[index_rows]]
            if both_directions:
                rotations.append(distinct[::-1][index_rows])
            for slot, rotation in enumerate(np.concatenate(rotations)):
                rows.append(index)
                slot_of.append(slot)
                pieces.append(rotation)
                flip.append(False)
        counts = np.array([len(p) for p in pieces])
        ordering_geoms = shapely.linestrings(
            np.concatenate(pieces), indices=np.repeat(np.arange(len(pieces)), counts)
        )
        rows_array = np.array(rows)
        sampled = self._sample(ordering_geoms, lengths[rows_array], dim)
        flipped = np.array(flip)
        sampled[flipped] = sampled[flipped, ::-1]
        sampled = sampled.astype(np.float32)
        self._clamp(sampled)
        out[rows_array, np.array(slot_of)] = sampled
        return out


def _roll_index(size: int, shifts: np.ndarray) -> np.ndarray:
    """[S, size] gather index: row s is `np.roll(range(size), s)`."""
    return (np.arange(size)[None, :] - np.asarray(shifts)[:, None]) % size


def _closed(index: np.ndarray) -> np.ndarray:
    """Append each row's first entry (re-close a rolled ring)."""
    return np.concatenate([index, index[:, :1]], axis=1)
