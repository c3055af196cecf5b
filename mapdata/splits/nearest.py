"""Each sample's distance to the nearest training sample (`nearest_train_m`), for converters
that are asked to record it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from mapdata.splits.tracks import Track
from mapdata.types import MapSample


@dataclass
class TrainingPositions:
    """The training split's sample positions per city (picklable: the trees are built on
    first use in each process)."""

    by_city: dict[str, np.ndarray]
    _trees: dict[str, cKDTree] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, tracks: Sequence[Track]) -> TrainingPositions:
        cities: dict[str, list[np.ndarray]] = {}
        for track in tracks:
            cities.setdefault(track.city, []).append(track.xy)
        return cls({city: np.concatenate(xy) for city, xy in sorted(cities.items())})

    def __getstate__(self) -> dict[str, object]:
        return {"by_city": self.by_city, "_trees": {}}

    def distances(self, city: str, xy: np.ndarray) -> np.ndarray:
        """[N] metres from each position [N, 2] to the nearest training sample of `city`
        (+inf where the city has none)."""
        if city not in self.by_city or not len(self.by_city[city]):
            return np.full(len(xy), np.inf)
        if city not in self._trees:
            self._trees[city] = cKDTree(self.by_city[city])
        return self._trees[city].query(np.asarray(xy, dtype=np.float64).reshape(-1, 2))[0]

    def annotate(self, results: Sequence[object]) -> list[object]:
        """The results with every MapSample's `nearest_train_m` set (discards unchanged)."""
        out: list[object] = []
        for result in results:
            if isinstance(result, MapSample):
                xy = np.asarray(result.ego2global)[:2, 3]
                distance = float(self.distances(result.location, xy[None])[0])
                result = replace(result, nearest_train_m=distance)
            out.append(result)
        return out
