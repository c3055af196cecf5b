"""`CameraReader`: one sample's camera images in the baseline's order, resized and padded to
one canvas, with their intrinsics, extrinsics and GT-frame → pixel matrices.

Works on decoded `MapSample`s (their `cameras` records and poses); `mapdata.cameras.source`
feeds it from a cache. `geometry` gives the matrices without reading a pixel (drawing on a
blank canvas); `read` and `read_batch` decode the images too.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mapdata.cameras.config import CameraConfig
from mapdata.cameras.decode import read_image
from mapdata.cameras.jitter import colour_jitter, jitter_rng
from mapdata.cameras.matrices import ego2img, ego_from_gt, ground_z, resize_intrinsics
from mapdata.converters.profile import DatasetProfile
from mapdata.converters.registry import get_profile
from mapdata.errors import InputError
from mapdata.types import CameraRecord, MapSample


@dataclass(frozen=True)
class CameraInputs:
    """One sample's cameras, in `names` order: images uint8 [N, 3, H, W] RGB (None from
    `geometry`), cam_intrinsics float32 [N, 3, 3] of the returned image, cam2ego float32
    [N, 4, 4] (ego_from_camera), ego2img float32 [N, 4, 4] (GT frame → homogeneous pixels,
    motion to each image's time included), ground_z (the ground's z in the GT frame), and the
    image files read."""

    names: tuple[str, ...]
    images: np.ndarray | None
    cam_intrinsics: np.ndarray
    cam2ego: np.ndarray
    ego2img: np.ndarray
    ground_z: float
    paths: tuple[Path, ...]

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the returned images."""
        if self.images is None:
            raise ValueError("geometry only: no images were read")
        return int(self.images.shape[3]), int(self.images.shape[2])


@dataclass(frozen=True)
class CameraBatch:
    """B samples' cameras stacked: images uint8 [B, N, 3, H, W], cam_intrinsics float32
    [B, N, 3, 3], cam2ego and ego2img float32 [B, N, 4, 4], ground_z float32 [B]."""

    names: tuple[str, ...]
    images: np.ndarray
    cam_intrinsics: np.ndarray
    cam2ego: np.ndarray
    ego2img: np.ndarray
    ground_z: np.ndarray

    def __len__(self) -> int:
        return len(self.images)


class CameraReader:
    """Reads the cameras of samples of one dataset (`dataset`, the cache's GT `origin`) from
    `root` as `config` says. The canvas (every returned image's size) is fixed by the first
    sample read, or by `config.pad_to`; `where` (the cache) is named in errors."""

    def __init__(
        self,
        dataset: str,
        origin: str,
        config: CameraConfig,
        root: str | Path,
        where: str | Path,
    ) -> None:
        profile = _profile(dataset)
        if config.scale is None and profile is None:
            raise ValueError(
                f"no profile of dataset {dataset!r}, so no default camera scale; give "
                "CameraConfig(scale=...)"
            )
        self.dataset = dataset
        self.origin = origin
        self.config = config
        self.root = Path(root)
        self.where = Path(where)
        self.scale = float(config.scale if config.scale is not None else profile.camera_scale)  # type: ignore[union-attr]
        self.order: tuple[str, ...] | None = profile.cameras if profile else None
        self.ego_ground_z = profile.ego_ground_z if profile else 0.0
        self.pad: tuple[int, int] | None = config.pad_to
        self.epoch = 0
        self._warned_poses = False

    # -- layout ----------------------------------------------------------------------------

    def records(self, sample: MapSample) -> list[CameraRecord]:
        """The sample's camera records in the dataset's order (InputError naming a missing
        one); for a dataset without a known order, as recorded."""
        if not sample.cameras:
            raise InputError(
                self.where,
                sample.sample_id,
                "sample has no camera records (an AV2 --frames poses cache has none): "
                "no images to read",
            )
        if self.order is None:
            return list(sample.cameras)
        by_name = {record.name: record for record in sample.cameras}
        missing = [name for name in self.order if name not in by_name]
        if missing:
            raise InputError(self.where, sample.sample_id, f"no camera record for {missing}")
        return [by_name[name] for name in self.order]

    def canvas(self, records: list[CameraRecord], sample_id: str) -> tuple[int, int]:
        """(width, height) of the returned images; the pad canvas is set by the first call."""
        if self.pad is None:
            self.pad = (max(r.width for r in records), max(r.height for r in records))
        for record in records:
            if record.width > self.pad[0] or record.height > self.pad[1]:
                raise InputError(
                    self.where,
                    sample_id,
                    f"camera {record.name} is {record.width} x {record.height} px, larger "
                    f"than the pad canvas {self.pad[0]} x {self.pad[1]}; give "
                    "CameraConfig(pad_to=(width, height))",
                )
        return _scaled(self.pad, self.scale)

    # -- matrices --------------------------------------------------------------------------

    def geometry(self, sample: MapSample) -> CameraInputs:
        """The sample's camera matrices, no pixel read."""
        records = self.records(sample)
        self.canvas(records, sample.sample_id)
        sizes = [(r.width, r.height) for r in records]
        intrinsics = np.stack(
            [
                resize_intrinsics(r.intrinsics, size, _scaled(size, self.scale))
                for r, size in zip(records, sizes, strict=True)
            ]
        )
        cam2ego = np.stack([np.asarray(r.cam2ego, np.float64) for r in records])
        matrix = ego2img(
            intrinsics,
            cam2ego,
            np.stack([self._camera_pose(r, sample) for r in records]),
            sample.ego2global,
            ego_from_gt(self.origin, sample.lidar2ego),
        )
        return CameraInputs(
            names=tuple(r.name for r in records),
            images=None,
            cam_intrinsics=intrinsics.astype(np.float32),
            cam2ego=cam2ego.astype(np.float32),
            ego2img=matrix.astype(np.float32),
            ground_z=ground_z(self.origin, sample.lidar2ego, self.ego_ground_z),
            paths=tuple(self.root / r.path for r in records),
        )

    def _camera_pose(self, record: CameraRecord, sample: MapSample) -> np.ndarray:
        if record.ego2global is not None:
            return np.asarray(record.ego2global, np.float64)
        if not self._warned_poses:
            self._warned_poses = True
            warnings.warn(
                f"{self.where}: no camera-time ego poses (a format-1 cache): ego2img uses the "
                "sample's pose and so leaves out the motion between lidar and camera times; "
                "rebuild the cache for exact matrices",
                stacklevel=3,
            )
        return np.asarray(sample.ego2global, np.float64)

    # -- images ----------------------------------------------------------------------------

    def read(self, sample: MapSample, out: np.ndarray | None = None) -> CameraInputs:
        """The sample's cameras with their images, decoded into `out` (a zero-filled
        [N, 3, H, W] uint8 array; allocated when None): the padding stays black."""
        inputs = self.geometry(sample)
        width, height = _scaled(self.pad, self.scale)  # type: ignore[arg-type]
        if out is None:
            out = np.zeros((len(inputs.names), 3, height, width), dtype=np.uint8)
        records = self.records(sample)
        for k, (record, path) in enumerate(zip(records, inputs.paths, strict=True)):
            size = (record.width, record.height)
            target = _scaled(size, self.scale)
            image = read_image(path, size, target, sample.sample_id)
            if self.config.colour_jitter > 0:
                rng = jitter_rng(self.config.seed, self.epoch, sample.sample_id, k)
                image = colour_jitter(image, self.config.colour_jitter, rng)
            blue, green, red = cv2.split(image)
            out[k, 0, : target[1], : target[0]] = red
            out[k, 1, : target[1], : target[0]] = green
            out[k, 2, : target[1], : target[0]] = blue
        return CameraInputs(
            inputs.names,
            out,
            inputs.cam_intrinsics,
            inputs.cam2ego,
            inputs.ego2img,
            inputs.ground_z,
            inputs.paths,
        )

    def read_batch(self, samples: list[MapSample]) -> CameraBatch:
        """Every sample's cameras, decoded straight into one [B, N, 3, H, W] array; the
        samples must have the same cameras (InputError naming the one that differs)."""
        if not samples:
            raise ValueError("read_batch needs at least one sample")
        names = [tuple(r.name for r in self.records(sample)) for sample in samples]
        for sample, sample_names in zip(samples, names, strict=True):
            if sample_names != names[0]:
                raise InputError(
                    self.where,
                    sample.sample_id,
                    f"cameras {list(sample_names)} differ from {list(names[0])} of "
                    f"{samples[0].sample_id} in the same batch",
                )
        self.canvas(self.records(samples[0]), samples[0].sample_id)
        width, height = _scaled(self.pad, self.scale)  # type: ignore[arg-type]
        images = np.zeros((len(samples), len(names[0]), 3, height, width), dtype=np.uint8)
        read = [self.read(sample, images[b]) for b, sample in enumerate(samples)]
        return CameraBatch(
            names=names[0],
            images=images,
            cam_intrinsics=np.stack([r.cam_intrinsics for r in read]),
            cam2ego=np.stack([r.cam2ego for r in read]),
            ego2img=np.stack([r.ego2img for r in read]),
            ground_z=np.array([r.ground_z for r in read], dtype=np.float32),
        )


def _profile(dataset: str) -> DatasetProfile | None:
    """The dataset's profile (camera order and defaults); None for a dataset without one (a
    synthetic test cache, say): its cameras keep their recorded order."""
    try:
        return get_profile(dataset)
    except ValueError:
        return None


def _scaled(size: tuple[int, int], scale: float) -> tuple[int, int]:
    """(w, h) resized by `scale`, rounded, at least 1 px."""
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


def stack_inputs(inputs: Sequence[CameraInputs]) -> CameraBatch:
    """One CameraBatch of per-sample inputs (images read; the same cameras and size)."""
    if not inputs or any(i.images is None for i in inputs):
        raise ValueError("stack_inputs needs at least one input, each with its images")
    names = inputs[0].names
    if any(i.names != names for i in inputs):
        raise ValueError("samples with different cameras cannot be stacked")
    return CameraBatch(
        names=names,
        images=np.stack([i.images for i in inputs]),  # type: ignore[misc]
        cam_intrinsics=np.stack([i.cam_intrinsics for i in inputs]),
        cam2ego=np.stack([i.cam2ego for i in inputs]),
        ego2img=np.stack([i.ego2img for i in inputs]),
        ground_z=np.array([i.ground_z for i in inputs], dtype=np.float32),
    )
