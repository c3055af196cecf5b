"""Camera inputs of a cache's samples: the camera columns read by row, the images from the
dataset root (`CameraConfig.root`, else the `dataset_root` the conversion recorded).

A `CameraSource` is what `MapDataset(..., cameras=...)` holds: picklable (its `MapCache`
reopens files in each DataLoader worker), so decoding runs in the workers.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mapdata.cache.manifest import MANIFEST_NAME
from mapdata.cache.reader import MapCache
from mapdata.cameras.config import CameraConfig
from mapdata.cameras.reader import CameraBatch, CameraInputs, CameraReader
from mapdata.errors import InputError

# What the camera matrices need of a row (ids and time come with every read).
CAMERA_COLUMNS = ("cameras", "camera_ego2global", "ego2global", "lidar2ego")


def dataset_root(cache: MapCache, config: CameraConfig) -> Path:
    """The folder the cache's image paths are relative to: `config.root`, else the manifest's
    `dataset_root`; InputError when neither names an existing folder."""
    recorded = cache.manifest.get("dataset_root")
    if config.root is None and recorded is None:
        raise InputError(
            cache.path / MANIFEST_NAME,
            None,
            "no dataset_root recorded (a cache converted before it was recorded, or written "
            "without one): give CameraConfig(root=DATASET_ROOT)",
        )
    root = Path(config.root if config.root is not None else recorded)  # type: ignore[arg-type]
    if not root.is_dir():
        given = "CameraConfig.root" if config.root is not None else "the manifest's dataset_root"
        raise InputError(root, None, f"dataset root ({given}) is not a folder")
    return root


class CameraSource:
    """The camera inputs of the samples of the cache at `path`, selected by `interval` /
    `interval_scope` exactly as `MapDataset` selects them (so position i is the same sample)."""

    def __init__(
        self,
        path: str | Path,
        config: CameraConfig,
        *,
        interval: int = 1,
        interval_scope: str = "split",
    ) -> None:
        self.cache = MapCache(
            path, interval=interval, interval_scope=interval_scope, columns=CAMERA_COLUMNS
        )
        self.config = config
        manifest = self.cache.manifest
        self.reader = CameraReader(
            str(manifest["dataset"]),
            self.cache.config.origin,
            config,
            dataset_root(self.cache, config),
            self.cache.path,
        )
        if len(self.cache):  # fix the canvas and refuse a cache without cameras, up front
            self.reader.geometry(self.cache[0])

    def set_epoch(self, epoch: int) -> None:
        """Draw other colour jitter from now on (as DistributedSampler.set_epoch; workers see
        it when they are started after the call, i.e. without persistent_workers)."""
        self.reader.epoch = int(epoch)

    def sample(self, index: int) -> CameraInputs:
        return self.reader.read(self.cache[index])

    def geometry(self, index: int) -> CameraInputs:
        return self.reader.geometry(self.cache[index])

    def batch(self, indices: Sequence[int]) -> CameraBatch:
        return self.reader.read_batch([self.cache[int(i)] for i in indices])
