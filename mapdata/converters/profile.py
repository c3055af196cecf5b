"""What the rest of mapdata knows about a dataset, in one frozen record per converter folder.

Each `mapdata/converters/<dataset>/profile.py` defines `PROFILE`, a `DatasetProfile`: the axes
and GT frame of the MapTR baseline's annotation (for the info-pickle export and the results
import), the baseline's camera order, the evaluation protocol (which frames are scored) and the
sample-id format. `compat/`, `eval/` and `mapgr/` read it through
`mapdata.converters.registry.get_profile` instead of branching on the dataset name, so a third
dataset is a new folder for them too. A profile module imports no devkit: it is cheap to load.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

# MapTR's axes relative to ours (x forward, y left): "right_forward" is nuScenes' (x right,
# y forward) = (-y, x); "forward_left" keeps ours.
MapTRAxes = Literal["right_forward", "forward_left"]


@dataclass(frozen=True)
class DatasetProfile:
    """One dataset's facts outside conversion.

    `maptr_dims` is the vertex size of the baseline's GT annotation (nuScenes 2, AV2 3 with z);
    `baseline_origin` the GT frame its annotation is in (the `--origin` a cache must have for
    the MapTR export); `cameras` the baseline's camera names in its order (the order the model
    sees the images in); `eval_interval` the protocol's frame selection (every Nth frame of the
    split sorted by timestamp; 1 is every frame) and `eval_protocol` its wording;
    `sample_id_format` how a sample id is made and `maptr_token_separator` what joins the id's
    two parts in the baseline's sample token (None: the token is the sample id itself).
    """

    name: str
    maptr_axes: MapTRAxes
    maptr_dims: int
    baseline_origin: str
    cameras: tuple[str, ...]
    eval_interval: int
    eval_protocol: str
    sample_id_format: str
    maptr_token_separator: str | None = None

    def to_maptr_axes(self, xy: np.ndarray) -> np.ndarray:
        """[..., >= 2] points of our GT frame -> [..., 2] in MapTR's axes (a new array)."""
        xy = np.asarray(xy)
        if self.maptr_axes == "right_forward":
            return np.stack([-xy[..., 1], xy[..., 0]], axis=-1)
        return xy[..., :2].copy()

    def from_maptr_axes(self, points: np.ndarray) -> np.ndarray:
        """[..., D >= 2] points in MapTR's axes -> [..., D] in our GT frame (a new array; a
        third coordinate, z, is kept as it is)."""
        points = np.asarray(points)
        if self.maptr_axes == "right_forward":
            xy = np.stack([points[..., 1], -points[..., 0]], axis=-1)
            return np.concatenate([xy, points[..., 2:]], axis=-1)
        return points.copy()

    def maptr_token(self, sample_id: str) -> str:
        """The baseline's sample token of one of our sample ids."""
        if self.maptr_token_separator is None:
            return sample_id
        return sample_id.replace("/", self.maptr_token_separator, 1)

    def sample_id_of_token(self, token: str) -> str:
        """Our sample id of a baseline sample token; ValueError when it has not the format."""
        if self.maptr_token_separator is None:
            return token
        scene, _, frame = token.rpartition(self.maptr_token_separator)
        if not scene or not frame.isdigit():
            raise ValueError(
                f"{self.name} token {token!r} is not "
                f"{self.sample_id_format.replace('/', self.maptr_token_separator)!r}"
            )
        return f"{scene}/{frame}"

    def protocol_line(self, interval: int) -> str:
        """How many frames `interval` scores, and whether that is this dataset's protocol."""
        which = "every frame" if interval == 1 else f"every {_ordinal(interval)} frame"
        if interval == self.eval_interval:
            return f"scoring {which} ({self.name} protocol: {self.eval_protocol})"
        return (
            f"scoring {which} (--interval {interval}; {self.name} protocol: {self.eval_protocol})"
        )


def _ordinal(n: int) -> str:
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"
