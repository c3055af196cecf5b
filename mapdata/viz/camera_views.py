"""The cameras of one sample for a picture: each camera's image (or None where the file is
missing), its size and its GT-frame → pixel matrix, at a display scale.

The matrices are the reader's (`mapdata.cameras.reader.CameraReader.geometry`), so the picture
shows exactly what a model is given. A sample without camera records (an AV2 `--frames poses`
cache) takes the cameras of its log's calibration under the dataset root (images at the
sample's own time, no motion): the map is then drawn over blank canvases.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mapdata.cameras.config import CameraConfig
from mapdata.cameras.decode import read_image
from mapdata.cameras.reader import CameraReader
from mapdata.errors import InputError
from mapdata.types import CameraRecord, MapSample

TILE_HEIGHT = 270  # px of a landscape camera in the picture


@dataclass(frozen=True)
class CameraView:
    """One camera as drawn: its name, the RGB image (None: blank, with `note` saying why),
    the image size (w, h) and ego2img (GT frame → homogeneous pixels of that size)."""

    name: str
    image: np.ndarray | None
    size: tuple[int, int]
    ego2img: np.ndarray
    note: str = ""


@dataclass(frozen=True)
class SampleViews:
    views: tuple[CameraView, ...]
    ground_z: float
    missing: int  # cameras drawn blank because their image file is missing or unreadable
    calibration_only: bool  # cameras taken from the log's calibration (no camera records)


def av2_calibration_cameras(sample: MapSample, root: Path) -> list[CameraRecord]:
    """The ring cameras of the sample's AV2 log (`root/<split>/<log>/calibration`) at the
    sample's time and pose; InputError when the log folder or its calibration is absent."""
    from mapdata.converters.av2.frames import RING_CAMERAS, read_calibration

    folders = [root / sample.scene_id, *sorted(root.glob(f"*/{sample.scene_id}"))]
    log_dir = next((f for f in folders if (f / "calibration").is_dir()), None)
    if log_dir is None:
        raise InputError(
            root,
            sample.sample_id,
            f"no camera records and no calibration folder of log {sample.scene_id}",
        )
    calibration = read_calibration(log_dir)
    assert calibration is not None
    records = []
    for name in RING_CAMERAS:
        intrinsics, width, height = calibration.cameras[name]
        path = log_dir / "sensors" / "cameras" / name / f"{sample.timestamp_ns}.jpg"
        records.append(
            CameraRecord(
                name,
                path.relative_to(root).as_posix(),
                sample.timestamp_ns,
                width,
                height,
                intrinsics,
                calibration.ego_from_sensor[name],
                sample.ego2global,
            )
        )
    return records


def sample_views(
    sample: MapSample, dataset: str, origin: str, root: Path | None, where: str | Path
) -> SampleViews:
    """Every camera of `sample` (in the dataset's order) at the display scale."""
    calibration_only = not sample.cameras
    if calibration_only:
        if dataset != "av2" or root is None:
            raise InputError(where, sample.sample_id, "sample has no camera records to draw")
        sample = dataclasses.replace(sample, cameras=av2_calibration_cameras(sample, root))
    scale = min(1.0, TILE_HEIGHT / min(c.height for c in sample.cameras))
    config = CameraConfig(scale=scale)
    reader = CameraReader(dataset, origin, config, root if root is not None else Path(), where)
    geometry = reader.geometry(sample)
    views, missing = [], 0
    for k, record in enumerate(reader.records(sample)):
        size = (record.width, record.height)
        target = (max(1, round(size[0] * scale)), max(1, round(size[1] * scale)))
        image, note = None, "no dataset root"
        if root is not None:
            try:
                image = read_image(geometry.paths[k], size, target, sample.sample_id)[..., ::-1]
                note = ""
            except InputError as error:
                missing += 1
                note = error.problem
        views.append(CameraView(record.name, image, target, geometry.ego2img[k], note))
    return SampleViews(tuple(views), geometry.ground_z, missing, calibration_only)
