"""The data model shared by converters, core, cache, trainer and evaluator.

Everything here is plain data: numpy arrays and frozen dataclasses, no dataset knowledge.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields
from enum import IntEnum, StrEnum
from typing import Any

import numpy as np


class MapClass(IntEnum):
    """Map-element class ids, as stored in the cache (`instance_class`)."""

    DIVIDER = 0
    PED_CROSSING = 1
    BOUNDARY = 2
    CENTERLINE = 3


# Names by class id. The default set is the three classes MapTR-family papers report;
# centerline (MapTRv2's fourth class) is opt-in. Ids never shift: a cache without centerlines
# simply has no class 3, and mask channel k is class id k.
ALL_CLASS_NAMES: tuple[str, ...] = ("divider", "ped_crossing", "boundary", "centerline")
CLASS_NAMES: tuple[str, ...] = ALL_CLASS_NAMES[:3]
CLASS_SETS: tuple[tuple[str, ...], ...] = (CLASS_NAMES, ALL_CLASS_NAMES)
GT_STYLES = ("maptrv2",)
ORIGINS = ("ego", "lidar")
# Mask line width bound: MapTR-style masks use 1-5 px; far wider lines blot out the map and
# rasterize for minutes (1000 px on a 200x100 mask), so a larger value is an argument error.
MAX_THICKNESS = 50
ORDERINGS = ("maptr_v2", "full")
# How `--interval k` picks frames: every k-th of the whole split sorted by timestamp (MapTRv2's
# protocol), or every k-th of each scene (the cache reader applies it).
INTERVAL_SCOPES = ("split", "scene")
# Value that pads unused orderings; far outside any ROI so it never wins a min.
PAD_VALUE = -10000.0


def num_orderings(num_points: int, mode: str) -> int:
    """P, the padded number of permutation-equivalent orderings per instance, for `mode`:
    num_points − 1 (maptr_v2) or twice that (full); never fewer than the 2 of an open line."""
    if mode not in ORDERINGS:
        raise ValueError(f"ordering must be one of {ORDERINGS}, got {mode!r}")
    return max(2, (num_points - 1) * (2 if mode == "full" else 1))


@dataclass(frozen=True)
class GTConfig:
    """Every knob that changes the ground truth; its hash names a cache.

    Orderings are derived at read time, so their mode (`ORDERINGS`) is an argument of the
    readers (`MapDataset`, `collate_batch`, `maptr_targets`), not a field here.

    roi is (x_min, y_min, x_max, y_max) in metres in the GT frame (x forward, y left).
    The raster has H = (x_max - x_min) / resolution rows and W = (y_max - y_min) / resolution
    columns; row 0 is the front edge, column 0 the left edge.
    """

    roi: tuple[float, float, float, float] = (-30.0, -15.0, 30.0, 15.0)
    num_points: int = 20
    origin: str = "ego"
    gt_style: str = "maptrv2"
    classes: tuple[str, ...] = CLASS_NAMES
    resolution: float = 0.3
    thickness: int = 3
    fill_ped_crossing: bool = False
    merged_mask: bool = False

    def __post_init__(self) -> None:
        roi = tuple(float(v) for v in self.roi)
        object.__setattr__(self, "roi", roi)
        object.__setattr__(self, "classes", tuple(self.classes))
        if len(roi) != 4 or not all(math.isfinite(v) for v in roi):
            raise ValueError(f"GTConfig.roi must be 4 finite numbers, got {self.roi!r}")
        x_min, y_min, x_max, y_max = roi
        if not (x_max > x_min and y_max > y_min):
            raise ValueError(f"GTConfig.roi must be non-empty (min < max on both axes), got {roi}")
        if isinstance(self.num_points, bool) or not isinstance(self.num_points, int):
            raise ValueError(f"GTConfig.num_points must be an int, got {self.num_points!r}")
        if self.num_points < 2:
            raise ValueError(f"GTConfig.num_points must be >= 2, got {self.num_points}")
        if self.origin not in ORIGINS:
            raise ValueError(f"GTConfig.origin must be one of {ORIGINS}, got {self.origin!r}")
        if self.gt_style not in GT_STYLES:
            raise ValueError(f"GTConfig.gt_style must be one of {GT_STYLES}, got {self.gt_style!r}")
        if self.classes not in CLASS_SETS:
            raise ValueError(
                f"GTConfig.classes must be one of {CLASS_SETS} (ids never shift), "
                f"got {self.classes!r}"
            )
        if not (isinstance(self.resolution, int | float) and self.resolution > 0):
            raise ValueError(f"GTConfig.resolution must be > 0, got {self.resolution!r}")
        for name, extent in (("x", x_max - x_min), ("y", y_max - y_min)):
            pixels = extent / self.resolution
            if abs(pixels - round(pixels)) > 1e-6:
                raise ValueError(
                    f"GTConfig.resolution={self.resolution} does not divide the ROI's {name} "
                    f"extent {extent} m into whole pixels"
                )
        if isinstance(self.thickness, bool) or not isinstance(self.thickness, int):
            raise ValueError(f"GTConfig.thickness must be an int, got {self.thickness!r}")
        if not 1 <= self.thickness <= MAX_THICKNESS:
            raise ValueError(
                f"GTConfig.thickness must be 1..{MAX_THICKNESS} px, got {self.thickness}"
            )

    @property
    def has_centerline(self) -> bool:
        """Whether the optional class 3 is built (docs/gt_rules.md, "Classes")."""
        return "centerline" in self.classes

    @property
    def raster_shape(self) -> tuple[int, int, int]:
        """(C, H, W) of the BEV mask."""
        x_min, y_min, x_max, y_max = self.roi
        height = round((x_max - x_min) / self.resolution)
        width = round((y_max - y_min) / self.resolution)
        channels = 1 if self.merged_mask else len(self.classes)
        return channels, height, width

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["roi"] = list(self.roi)
        data["classes"] = list(self.classes)
        return data

    def to_json(self) -> str:
        """Canonical JSON: sorted keys, no whitespace; the input of `config_hash`."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @property
    def config_hash(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GTConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"GTConfig: unknown field(s) {unknown}")
        values = dict(data)
        if "roi" in values:
            values["roi"] = tuple(values["roi"])
        if "classes" in values:
            values["classes"] = tuple(values["classes"])
        return cls(**values)


@dataclass(frozen=True)
class MapInstance:
    """One map element in the GT frame: a polyline of K vertices, [K, 2] or [K, 3] float64."""

    class_id: MapClass
    polyline: np.ndarray
    closed: bool = False


@dataclass(frozen=True)
class CameraRecord:
    """One camera image of a sample; path is relative to the dataset root."""

    name: str
    path: str
    timestamp_ns: int
    width: int
    height: int
    intrinsics: np.ndarray  # [3, 3]
    cam2ego: np.ndarray  # [4, 4], ego_from_camera (the cache column's name)
    # global_from_ego at the image's own timestamp (format 2; None where not recorded).
    ego2global: np.ndarray | None = None
    # The dataset's id of the image record (nuScenes sample_data token); None where it has none.
    token: str | None = None


@dataclass
class MapSample:
    """One cached sample: metadata, instances and their fixed-number points, and the mask.

    Field names match the cache columns (docs/design.md, "Cache format"). Instance arrays:
    instance_class int8 [N], instance_closed bool [N], instance_polyline a list of N float32
    [K_i, 3] arrays (z = 0 for 2D datasets), instance_points float32 [N, num_points, 3],
    mask uint8 [C, H, W].
    """

    sample_id: str
    dataset: str
    split: str
    scene_id: str
    location: str
    timestamp_ns: int
    ego2global: np.ndarray  # float64 [4, 4], global_from_ego (the cache column's name)
    lidar2ego: np.ndarray  # float64 [4, 4], ego_from_lidar (the cache column's name)
    cameras: list[CameraRecord] = field(default_factory=list)
    instance_class: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    instance_closed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    instance_polyline: list[np.ndarray] = field(default_factory=list)
    instance_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3), np.float32))
    mask: np.ndarray | None = None
    # Format 2 (None where not recorded): the lidar sweep's file relative to the dataset root,
    # and the previous / next sample of the scene in time order ("" at the scene's ends).
    lidar_path: str | None = None
    prev_sample_id: str | None = None
    next_sample_id: str | None = None
    # Format 3 (None where not computed): metres from this sample's ego position to the nearest
    # sample of the split set's training split in the same city (inf: the city has none).
    nearest_train_m: float | None = None

    @property
    def num_instances(self) -> int:
        return len(self.instance_class)


class DiscardReason(StrEnum):
    """Why a frame is not a sample, for every dataset; the manifest counts discards by value.

    A frame with no map element is not a discard: it is a sample with zero instances
    (docs/core.md, "Converter policy").
    """

    POSE_GAP = "pose_gap"  # no ego pose near the frame's time
    MISSING_CAMERA = "missing_camera"  # a required camera image is absent or off-time
    MISSING_LIDAR = "missing_lidar"  # the frame's lidar sweep is absent


@dataclass(frozen=True)
class Discard:
    """A frame a converter could not turn into a sample; counted by reason in the manifest."""

    sample_id: str
    reason: DiscardReason
