"""`CameraConfig`: how `MapDataset(..., cameras=...)` reads a sample's camera images.

The per-dataset defaults (camera order, image scale, the ground's height in the ego frame) are
the dataset's profile (`mapdata.converters.<dataset>.profile`: `cameras`, `camera_scale`,
`ego_ground_z`).

The defaults are the paper's (MapGR, after MapTRv2): nuScenes images ×0.5; AV2 images padded
to 2048 × 2048 (the smallest canvas that holds the portrait front camera and the landscape
others) and then ×0.3. Padding adds black pixels on the right and at the bottom, so it leaves
the intrinsics unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

# Largest resize factor accepted: above 1 the reader would only invent pixels.
MAX_SCALE = 1.0


@dataclass(frozen=True)
class CameraConfig:
    """How to read the camera images of each sample.

    `scale`: resize factor applied to each camera's recorded image size (None: the dataset's
    default, its profile's `camera_scale`). `pad_to`: (width, height) in recorded pixels of
    the canvas every image is padded to before scaling (None: the smallest canvas holding
    every camera of the first sample, so all images of a dataset share one size). `root`: the
    dataset root the recorded image paths are relative to (None: the `dataset_root` the
    conversion recorded in the cache's manifest). `colour_jitter`: strength of a seeded
    photometric augmentation (brightness, contrast, saturation each drawn in [1 - j, 1 + j];
    0 = none); never geometric, so the matrices stay exact. `seed`: its seed.
    """

    scale: float | None = None
    pad_to: tuple[int, int] | None = None
    root: str | Path | None = None
    colour_jitter: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.scale is not None:
            if isinstance(self.scale, bool) or not isinstance(self.scale, int | float):
                raise ValueError(f"CameraConfig.scale must be a number, got {self.scale!r}")
            if not (math.isfinite(self.scale) and 0 < self.scale <= MAX_SCALE):
                raise ValueError(
                    f"CameraConfig.scale must be in (0, {MAX_SCALE}], got {self.scale}"
                )
        if self.pad_to is not None:
            pad = tuple(self.pad_to)
            if len(pad) != 2 or not all(
                isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in pad
            ):
                raise ValueError(
                    "CameraConfig.pad_to must be (width, height) positive ints, "
                    f"got {self.pad_to!r}"
                )
            object.__setattr__(self, "pad_to", pad)
        jitter = self.colour_jitter
        if isinstance(jitter, bool) or not isinstance(jitter, int | float) or not 0 <= jitter < 1:
            raise ValueError(f"CameraConfig.colour_jitter must be in [0, 1), got {jitter!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"CameraConfig.seed must be an int >= 0, got {self.seed!r}")
