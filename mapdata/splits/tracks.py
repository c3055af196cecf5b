"""A scene's (log's) drive as the splits see it: where its samples are, in its city's frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Track:
    """The samples of one scene / log: positions [N, 2] and headings [N] (radians) in the
    city's global frame, in time order. `scene` is the name split lists use (nuScenes scene
    name, AV2 log id)."""

    scene: str
    city: str
    xy: np.ndarray
    yaw: np.ndarray

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy, dtype=np.float64).reshape(-1, 2)
        yaw = np.asarray(self.yaw, dtype=np.float64).reshape(-1)
        if len(xy) != len(yaw):
            raise ValueError(f"track {self.scene}: {len(xy)} positions but {len(yaw)} headings")
        if not np.isfinite(xy).all() or not np.isfinite(yaw).all():
            raise ValueError(f"track {self.scene}: a position or heading is not finite")
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "yaw", yaw)

    @property
    def num_samples(self) -> int:
        return len(self.xy)
