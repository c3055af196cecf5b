"""The nuScenes converter: one task per scene, the devkit loaded once per worker process.

`list_tasks` reads only scene.json (the devkit is loaded in the workers by `worker_init`);
`convert_task` converts one scene with `scene.convert_scene`. The devkit and the GT rules are
imported on first conversion only, so the options (`--help`) load neither.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Self

from mapdata.converters.base import DatasetConverter, TaskListing
from mapdata.converters.nuscenes.profile import PROFILE
from mapdata.converters.nuscenes.tables import (
    SPLITS,
    check_dataroot,
    load_devkit,
    preload_devkit,
    read_table,
    split_scene_names,
)
from mapdata.errors import InputError
from mapdata.types import Discard, GTConfig, MapSample


@dataclass(frozen=True)
class NuScenesTask:
    """One scene to convert; picklable, sorted by `scene_id` (the scene token)."""

    scene_id: str
    scene_name: str


class NuScenesConverter(DatasetConverter):
    """nuScenes: samples, poses and calibrations via `NuScenes`, maps via `NuScenesMap`."""

    name = PROFILE.name
    default_origin = "lidar"

    def __init__(self, root: str | Path, version: str, split: str, config: GTConfig) -> None:
        if split not in SPLITS:
            raise ValueError(f"unknown nuScenes split {split!r}; expected one of {SPLITS}")
        super().__init__(config)
        self.root = str(root)
        self.version = version
        self.split = split

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--root", type=Path, required=True, help="nuScenes dataroot (required)")
        parser.add_argument(
            "--version", required=True, help="table folder, e.g. v1.0-trainval (required)"
        )
        parser.add_argument(
            "--split",
            required=True,
            choices=SPLITS,
            help="the official scene split; mini_* need v1.0-mini (required)",
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace, config: GTConfig) -> Self:
        return cls(args.root, args.version, args.split, config)

    def versions(self) -> dict[str, str]:
        from importlib import metadata  # ~0.1 s: not on the --help path

        return {"nuscenes-devkit": metadata.version("nuscenes-devkit")}

    def source_options(self) -> dict[str, str | int | float | bool]:
        return {"version": self.version}

    def list_tasks(self) -> TaskListing:
        """One task per scene of the split present under the root, sorted by scene token.

        InputError when the dataroot is bad or holds no scene of the split; ValueError for a
        split the version does not have.
        """
        table_root = check_dataroot(self.root, self.version)
        names = set(split_scene_names(self.split, self.version))
        path = table_root / "scene.json"
        tasks = []
        for scene in read_table(path):
            try:
                if scene["name"] in names:
                    tasks.append(NuScenesTask(scene["token"], scene["name"]))
            except KeyError as error:
                raise InputError(path, scene.get("token"), f"scene lacks {error}") from None
        if not tasks:
            raise InputError(path, None, f"no scene of split {self.split!r} found")
        return TaskListing(tuple(sorted(tasks, key=lambda task: task.scene_id)))

    def worker_init(self) -> None:
        preload_devkit(self.root, self.version)

    def convert_task(
        self, task: NuScenesTask, skip_ids: frozenset[str]
    ) -> list[MapSample | Discard]:
        from mapdata.converters.nuscenes.scene import convert_scene

        nusc = load_devkit(self.root, self.version)
        return convert_scene(
            nusc, self.root, self.version, self.split, task.scene_id, self.config, skip_ids
        )


CONVERTER = NuScenesConverter
