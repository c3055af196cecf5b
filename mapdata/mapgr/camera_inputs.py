"""Camera inputs of the trainer's batches: images and `ego2img` from a cache's camera records.

Interim: the reader's camera API (`MapDataset(cameras=CameraConfig(...))`, issue 23 item 1) is
being built beside this trainer; until it lands, this module reads the same batch keys from the
cache's camera records and the dataset's JPEG files, with the same meaning:
"images" uint8 [B, N, 3, H, W] RGB, "ego2img" float32 [B, N, 4, 4] (a GT-frame point [x, y, z, 1]
to homogeneous pixels of the returned image, each camera's own ego pose included) and
"ground_z" float32 [B] (the ego frame's z = 0 in the GT frame). It is replaced by the reader's
loader when that lands.

The GT frame in global coordinates: nuScenes' 2D GT is the yaw-only frame of the origin sensor
(`Frame.from_pose`), placed at the sensor's height; AV2's 3D GT is the ego frame itself.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from mapdata.errors import InputError
from mapdata.geometry import Frame
from mapdata.types import MapSample

# cv2.imread flags that decode at 1/2, 1/4, 1/8 of the size straight from the JPEG's DCT.
_REDUCED = {
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


@dataclass(frozen=True)
class CameraInputs:
    """What the trainer reads of the cameras: `scale` of the recorded image size (None: as
    recorded); `root` the dataset folder the cached image paths are relative to."""

    root: str
    scale: float | None = None

    def __post_init__(self) -> None:
        if self.scale is not None and not 0.0 < self.scale <= 1.0:
            raise ValueError(f"camera image scale must be in (0, 1], got {self.scale}")


def global_from_gt(sample: MapSample, origin: str) -> np.ndarray:
    """The GT frame's pose in global coordinates (4 x 4)."""
    if sample.dataset == "av2":
        return np.asarray(sample.ego2global, np.float64)
    frame = Frame.from_pose(sample.ego2global, origin, sample.lidar2ego)
    sensor = np.asarray(sample.ego2global, np.float64)
    if origin == "lidar":
        sensor = sensor @ np.asarray(sample.lidar2ego, np.float64)
    pose = np.eye(4)
    pose[:2, :2] = frame.rotation()
    pose[:2, 3] = frame.center_xy
    pose[2, 3] = sensor[2, 3]
    return pose


def resize_intrinsics(intrinsics: np.ndarray, ratio_x: float, ratio_y: float) -> np.ndarray:
    """Intrinsics of an image resized by (ratio_x, ratio_y), pixel centres at integers."""
    resize = np.array(
        [[ratio_x, 0.0, (ratio_x - 1) / 2], [0.0, ratio_y, (ratio_y - 1) / 2], [0.0, 0.0, 1.0]]
    )
    return resize @ np.asarray(intrinsics, np.float64)


@dataclass(frozen=True)
class _SampleCameras:
    sample_id: str
    paths: tuple[Path, ...]
    sizes: tuple[tuple[int, int], ...]  # (width, height) as recorded
    ego2img: np.ndarray  # float32 [N, 4, 4], for the returned size
    ground_z: float


class CameraReader:
    """Images and calibration of a cache's samples, per sample index (static parts memoized)."""

    def __init__(self, inputs: CameraInputs, origin: str, where: str | Path) -> None:
        self.inputs = inputs
        self.origin = origin
        self.where = where
        self._static: dict[int, _SampleCameras] = {}

    def _target_size(self, width: int, height: int) -> tuple[int, int]:
        if self.inputs.scale is None:
            return width, height
        return max(1, round(width * self.inputs.scale)), max(1, round(height * self.inputs.scale))

    def _prepare(self, index: int, sample: MapSample) -> _SampleCameras:
        if not sample.cameras:
            raise InputError(self.where, sample.sample_id, "the sample has no camera records")
        gt_pose = global_from_gt(sample, self.origin)
        ego_z = np.asarray(sample.ego2global, np.float64)[2, 3]
        matrices, paths, sizes = [], [], []
        for camera in sample.cameras:
            ego2global = camera.ego2global if camera.ego2global is not None else sample.ego2global
            width, height = self._target_size(camera.width, camera.height)
            intrinsics = resize_intrinsics(
                camera.intrinsics, width / camera.width, height / camera.height
            )
            projection = np.eye(4)
            projection[:3, :3] = intrinsics
            cam_from_gt = (
                np.linalg.inv(np.asarray(camera.cam2ego, np.float64))
                @ np.linalg.inv(np.asarray(ego2global, np.float64))
                @ gt_pose
            )
            matrices.append(projection @ cam_from_gt)
            paths.append(Path(self.inputs.root) / camera.path)
            sizes.append((camera.width, camera.height))
        ground_z = 0.0 if sample.dataset == "av2" else float(ego_z - gt_pose[2, 3])
        static = _SampleCameras(
            sample.sample_id,
            tuple(paths),
            tuple(sizes),
            np.stack(matrices).astype(np.float32),
            ground_z,
        )
        self._static[index] = static
        return static

    def _read_image(self, path: Path, size: tuple[int, int], sample_id: str) -> np.ndarray:
        width, height = size
        target = self._target_size(width, height)
        factor = round(width / target[0]) if target[0] else 1
        flag = _REDUCED.get(factor, cv2.IMREAD_COLOR)
        image = cv2.imread(str(path), flag) if path.is_file() else None
        if image is None:
            raise InputError(path, sample_id, "camera image missing or unreadable")
        if (image.shape[1], image.shape[0]) != target:
            image = cv2.resize(image, target, interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(image[:, :, ::-1].transpose(2, 0, 1))

    def read(
        self, indices: Sequence[int], sample_of: Callable[[int], MapSample]
    ) -> dict[str, torch.Tensor]:
        """The batch's "images", "ego2img" and "ground_z" of these sample indices
        (`sample_of(i)` is read only for a sample not seen before)."""
        statics = [self._static.get(i) or self._prepare(i, sample_of(i)) for i in indices]
        images = [
            np.stack(
                [
                    self._read_image(path, size, st.sample_id)
                    for path, size in zip(st.paths, st.sizes, strict=True)
                ]
            )
            for st in statics
        ]
        shapes = {image.shape for image in images}
        if len(shapes) != 1:
            raise InputError(self.where, statics[0].sample_id, f"camera images differ: {shapes}")
        return {
            "images": torch.from_numpy(np.stack(images)),
            "ego2img": torch.from_numpy(np.stack([st.ego2img for st in statics])),
            "ground_z": torch.tensor([st.ground_z for st in statics], dtype=torch.float32),
        }
