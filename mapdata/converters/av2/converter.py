"""The Argoverse 2 converter: one task per log, each log's frames to MapSamples.

`Av2Converter.list_tasks` lists the logs of a split (the baseline's broken-map logs left out
unless asked); `convert_task` reads the log's map once, indexes it, picks the frames and builds
each frame's GT with the core's `make_sample`, all frames of the log in one batch, plus what
an info-pickle export needs (lidar file, camera-time ego poses, prev/next frame of the log).
Bad input raises `InputError` (that log fails, others go on); frames that cannot become
samples are returned as counted `Discard`s. The devkit and the GT rules are imported on first
conversion only, so the options (`--help`) load neither.
"""

from __future__ import annotations

import argparse
import importlib
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Self

from mapdata.converters.av2.frames import (
    FRAME_MODES,
    ego_from_lidar,
    pose_frames,
    read_calibration,
    read_poses,
    sensor_frames,
)
from mapdata.converters.av2.logs import list_logs
from mapdata.converters.av2.profile import PROFILE
from mapdata.converters.base import DatasetConverter, TaskListing
from mapdata.errors import InputError
from mapdata.types import Discard, GTConfig, MapSample

# What converting a log imports (the devkit's map API and geometry, the GT rules).
_CONVERSION_MODULES = (
    "av2.geometry.geometry",
    "mapdata.converters.av2.gt",
    "mapdata.converters.av2.log_map",
    "mapdata.sample",
)


@dataclass(frozen=True)
class Av2LogTask:
    """One log to convert (picklable); camera paths are made relative to `dataset_root`."""

    scene_id: str
    log_dir: str
    dataset_root: str


class Av2Converter(DatasetConverter):
    """Argoverse 2 sensor logs: one sample per lidar sweep, or per 1/hz tick of the poses."""

    name = PROFILE.name
    default_origin = "ego"

    def __init__(
        self,
        root: Path,
        split: str,
        config: GTConfig,
        *,
        frames: str = "sensor",
        hz: float = 10.0,
        include_failed_logs: bool = False,
    ) -> None:
        if frames not in FRAME_MODES:
            raise ValueError(f"--frames must be one of {FRAME_MODES}, got {frames!r}")
        if not (math.isfinite(hz) and hz > 0):
            raise ValueError(f"--hz must be a finite number > 0, got {hz}")
        if config.origin != "ego":
            raise ValueError("AV2 GT is built in the ego frame: --origin must be ego")
        super().__init__(config)
        self.root = Path(root)
        self.split = split
        self.frames = frames
        self.hz = float(hz)
        self.include_failed_logs = include_failed_logs

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument(
            "--root", required=True, type=Path, help="dataset root or split folder (required)"
        )
        parser.add_argument("--split", required=True, help="train, val or test (required)")
        parser.add_argument(
            "--frames",
            choices=FRAME_MODES,
            default="sensor",
            help="sensor: lidar sweeps with all ring cameras; poses: 1/hz ticks of the ego "
            "poses (default: %(default)s)",
        )
        parser.add_argument(
            "--hz", type=float, default=10.0, help="frame rate of --frames poses (default: 10)"
        )
        parser.add_argument(
            "--include-failed-logs",
            action="store_true",
            help="also convert the logs the baseline drops for broken maps (default: off)",
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace, config: GTConfig) -> Self:
        return cls(
            args.root,
            args.split,
            config,
            frames=args.frames,
            hz=args.hz,
            include_failed_logs=args.include_failed_logs,
        )

    def versions(self) -> dict[str, str]:
        from importlib import metadata  # ~0.1 s: not on the --help path

        return {"av2": metadata.version("av2")}

    def source_options(self) -> dict[str, str | int | float | bool]:
        return {
            "frames": self.frames,
            "hz": self.hz,
            "include_failed_logs": self.include_failed_logs,
        }

    def list_tasks(self) -> TaskListing:
        """One task per log of the split, in log-id order (the split folder scanned once)."""
        listing = list_logs(self.root, self.split, self.include_failed_logs)
        if not listing.log_dirs:
            raise InputError(listing.split_dir, self.split, "no AV2 logs in this split folder")
        root = str(listing.dataset_root)
        tasks = tuple(Av2LogTask(p.name, str(p), root) for p in listing.log_dirs)
        return TaskListing(tasks, listing.notes())

    def worker_init(self) -> None:
        """Import the devkit and the GT rules once per worker, before its first log (so the
        summary counts them as start-up, not as the first log's conversion)."""
        for module in _CONVERSION_MODULES:
            importlib.import_module(module)

    def convert_task(self, task: Av2LogTask, skip_ids: frozenset[str]) -> list[MapSample | Discard]:
        """Every frame of one log as a MapSample (or a Discard), sorted by timestamp.

        Frames whose sample id is in `skip_ids` (already cached) are not built again.
        """
        from mapdata.converters.av2.gt import log_instances
        from mapdata.converters.av2.index import LogIndex
        from mapdata.converters.av2.log_map import load_log_map
        from mapdata.sample import make_sample

        log_dir = Path(task.log_dir)
        log_map = load_log_map(log_dir)
        calibration = read_calibration(log_dir)
        poses = read_poses(log_dir)
        if self.frames == "poses":
            specs, discards = pose_frames(log_dir.name, poses, self.hz)
        else:
            specs, discards = sensor_frames(log_dir, Path(task.dataset_root), poses, calibration)
        index = LogIndex(log_map)
        lidar_to_ego = ego_from_lidar(calibration)
        results: list[tuple[int, MapSample | Discard]] = [
            (int(d.sample_id.rsplit("/", 1)[1]), d) for d in discards
        ]
        ids = [f"{log_dir.name}/{spec.timestamp_ns}" for spec in specs]  # in time order
        neighbours = {
            sample_id: (ids[i - 1] if i else "", ids[i + 1] if i + 1 < len(ids) else "")
            for i, sample_id in enumerate(ids)
        }
        todo = [spec for spec in specs if f"{log_dir.name}/{spec.timestamp_ns}" not in skip_ids]
        city_from_ego = poses.matrices[[spec.pose_index for spec in todo]]
        frame_ids = [f"{log_dir.name}/{spec.timestamp_ns}" for spec in todo]
        # All frames in one batch.
        instances = log_instances(index, city_from_ego, self.config, frame_ids)
        for spec, pose, frame in zip(todo, city_from_ego, instances, strict=True):
            sample_id = f"{log_dir.name}/{spec.timestamp_ns}"
            sample = make_sample(
                sample_id=sample_id,
                dataset=self.name,
                split=self.split,
                scene_id=log_dir.name,
                location=log_map.city,
                timestamp_ns=spec.timestamp_ns,
                ego2global=pose,
                lidar2ego=lidar_to_ego,
                cameras=spec.cameras,
                instances=frame,
                config=self.config,
            )
            prev_id, next_id = neighbours[sample_id]
            sample = replace(
                sample, lidar_path=spec.lidar_path, prev_sample_id=prev_id, next_sample_id=next_id
            )
            results.append((spec.timestamp_ns, sample))
        results.sort(key=lambda item: item[0])
        return [result for _, result in results]


CONVERTER = Av2Converter
