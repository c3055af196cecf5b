"""A geographically disjoint split computed from the ego poses alone (split set `geo`).

Two scenes of one city are *linked* when a sample of one lies within `distance` of a sample
of the other; linked scenes form one group (connected components). Whole groups go to the
splits, city by city, so that no sample of one split lies within `distance` of a sample of
another. With the default distance, the full diagonal of the ROI, no BEV patch of one split
can overlap a patch of another (two patches whose centres are farther apart than the sum of
their half-diagonals are disjoint, whatever their headings).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mapdata.splits.tracks import Track


@dataclass(frozen=True)
class GeoSplitOptions:
    """Targets of the geo split: split name -> share of each city's samples (summing to 1),
    the linking distance in metres and the seed that breaks ties between equal groups."""

    ratios: dict[str, float] = field(default_factory=lambda: {"train": 0.8, "val": 0.2})
    distance: float = 2 * math.hypot(30.0, 15.0)
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.ratios or any(not (0 <= r <= 1) for r in self.ratios.values()):
            raise ValueError(f"geo split ratios must lie in [0, 1], got {self.ratios}")
        if not math.isclose(sum(self.ratios.values()), 1.0, abs_tol=1e-9):
            raise ValueError(f"geo split ratios must sum to 1, got {self.ratios}")
        if not (math.isfinite(self.distance) and self.distance > 0):
            raise ValueError(f"geo split distance must be > 0 m, got {self.distance}")


class _UnionFind:
    def __init__(self, size: int) -> None:
        self.parent = list(range(size))

    def find(self, item: int) -> int:
        root = item
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[item] != root:  # path compression
            self.parent[item], item = root, self.parent[item]
        return root

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def _candidate_pairs(
    tracks: Sequence[Track], members: list[int], cell: float
) -> list[tuple[int, int]]:
    """Pairs (i < j) of tracks with samples in the same or neighbouring grid cells of size
    `cell`: every pair closer than `cell` is among them."""
    occupied: dict[tuple[int, int], set[int]] = defaultdict(set)
    for index in members:
        for cx, cy in np.unique(np.floor(tracks[index].xy / cell).astype(np.int64), axis=0):
            occupied[(int(cx), int(cy))].add(index)
    pairs: set[tuple[int, int]] = set()
    for (cx, cy), here in occupied.items():
        near: set[int] = set()
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                near |= occupied.get((cx + dx, cy + dy), set())
        for i in here:
            pairs.update((i, j) for j in near if i < j)
    return sorted(pairs)


def linked_groups(tracks: Sequence[Track], distance: float) -> list[list[int]]:
    """Groups of track indices (each sorted; groups ordered by their first index): tracks of
    one city linked, directly or through others, by samples within `distance` metres."""
    from scipy.spatial import cKDTree  # loaded by the split only, not by the CLI options

    groups = _UnionFind(len(tracks))
    by_city: dict[str, list[int]] = defaultdict(list)
    for index, track in enumerate(tracks):
        if track.num_samples:
            by_city[track.city].append(index)
    for city in sorted(by_city):
        members = by_city[city]
        trees = {i: cKDTree(tracks[i].xy) for i in members}
        for i, j in _candidate_pairs(tracks, members, distance):
            if groups.find(i) == groups.find(j):
                continue
            nearest, _ = trees[j].query(tracks[i].xy, distance_upper_bound=distance * (1 + 1e-12))
            if np.min(nearest) <= distance:
                groups.union(i, j)
    found: dict[int, list[int]] = defaultdict(list)
    for index in range(len(tracks)):
        found[groups.find(index)].append(index)
    return sorted(found.values(), key=lambda group: group[0])


def _assign(sizes: list[int], ratios: dict[str, float], seed: int) -> list[str]:
    """A split per group: largest groups first (a seeded draw orders groups of equal size),
    each to the split furthest below its target share of the city's samples."""
    order_key = np.random.default_rng(seed).permutation(len(sizes))
    order = sorted(range(len(sizes)), key=lambda g: (-sizes[g], order_key[g]))
    total = sum(sizes)
    assigned = dict.fromkeys(ratios, 0)
    chosen = [""] * len(sizes)
    for g in order:
        # The largest deficit wins; ties go to the split listed first.
        split = max(ratios, key=lambda s: ratios[s] * total - assigned[s])
        chosen[g] = split
        assigned[split] += sizes[g]
    return chosen


def geo_split(tracks: Sequence[Track], options: GeoSplitOptions) -> dict[str, list[str]]:
    """Split name -> scene names (sorted), whole linked groups per split, city by city."""
    groups = linked_groups(tracks, options.distance)
    by_city: dict[str, list[list[int]]] = defaultdict(list)
    for group in groups:
        by_city[tracks[group[0]].city].append(group)
    result: dict[str, list[str]] = {split: [] for split in options.ratios}
    for city in sorted(by_city):
        city_groups = by_city[city]
        sizes = [sum(tracks[i].num_samples for i in group) for group in city_groups]
        for group, split in zip(
            city_groups, _assign(sizes, options.ratios, options.seed), strict=True
        ):
            result[split].extend(tracks[i].scene for i in group)
    return {split: sorted(names) for split, names in result.items()}
