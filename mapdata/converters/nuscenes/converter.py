"""The nuScenes converter: one task per scene, the devkit loaded once per worker process.

`list_tasks` reads only scene.json (the devkit is loaded in the workers by `worker_init`);
`convert_task` converts one scene with `scene.convert_scene`. The devkit and the GT rules are
imported on first conversion only, so the options (`--help`) load neither.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Self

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
from mapdata.splits.geo import GeoSplitOptions
from mapdata.splits.options import add_split_set_options, geo_options, split_set_source_options
from mapdata.types import Discard, GTConfig, MapSample

if TYPE_CHECKING:
    from mapdata.splits.assign import SplitAssignment
    from mapdata.splits.nearest import TrainingPositions


@dataclass(frozen=True)
class NuScenesTask:
    """One scene to convert; picklable, sorted by `scene_id` (the scene token)."""

    scene_id: str
    scene_name: str


class NuScenesConverter(DatasetConverter):
    """nuScenes: samples, poses and calibrations via `NuScenes`, maps via `NuScenesMap`."""

    name = PROFILE.name
    default_origin = "lidar"

    def __init__(
        self,
        root: str | Path,
        version: str,
        split: str,
        config: GTConfig,
        *,
        split_set: str = "official",
        geo: GeoSplitOptions | None = None,
        nearest_train: bool = False,
    ) -> None:
        if split_set == "official" and split not in SPLITS:
            raise ValueError(f"unknown nuScenes split {split!r}; expected one of {SPLITS}")
        super().__init__(config)
        self.root = str(root)
        self.version = version
        self.split = split
        self.split_set = split_set
        self.geo = geo or GeoSplitOptions()
        self.nearest_train = nearest_train
        self._training: TrainingPositions | None = None  # set by list_tasks

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--root", type=Path, required=True, help="nuScenes dataroot (required)")
        parser.add_argument(
            "--version", required=True, help="table folder, e.g. v1.0-trainval (required)"
        )
        parser.add_argument(
            "--split",
            required=True,
            help=f"a split of --split-set: official {', '.join(SPLITS)} (mini_* need v1.0-mini); "
            "streammapnet train, val; lilja-near train, val, test; lilja-far train_a, val_a, "
            "train_b, val_b; geo: the names of --geo-ratios (required)",
        )
        add_split_set_options(parser)

    @classmethod
    def from_args(cls, args: argparse.Namespace, config: GTConfig) -> Self:
        return cls(
            args.root,
            args.version,
            args.split,
            config,
            split_set=args.split_set,
            geo=geo_options(args, config.roi),
            nearest_train=args.nearest_train,
        )

    def versions(self) -> dict[str, str]:
        from importlib import metadata  # ~0.1 s: not on the --help path

        return {"nuscenes-devkit": metadata.version("nuscenes-devkit")}

    def source_options(self) -> dict[str, str | int | float | bool]:
        options = split_set_source_options(self.split_set, self.geo, self.nearest_train)
        return {"version": self.version, **options}

    def list_tasks(self) -> TaskListing:
        """One task per scene of the split present under the root, sorted by scene token.

        InputError when the dataroot is bad or holds no scene of the split; ValueError for a
        split the version does not have.
        """
        table_root = check_dataroot(self.root, self.version)
        path = table_root / "scene.json"
        scenes: dict[str, str] = {}  # name -> token
        for scene in read_table(path):
            try:
                scenes[scene["name"]] = scene["token"]
            except KeyError as error:
                raise InputError(path, scene.get("token"), f"scene lacks {error}") from None
        from mapdata.converters.nuscenes.tracks import official_splits, scene_tracks
        from mapdata.splits.assign import assign_splits

        notes: tuple[str, ...] = ()
        assignment = assign_splits(
            self.split_set,
            self.name,
            scenes,
            official_splits(self.version),
            geo=self.geo,
            tracks=lambda: scene_tracks(self.root, self.version),
        )
        if self.split_set == "official":
            names = set(split_scene_names(self.split, self.version))
        else:
            names = set(assignment.names(self.split))
            notes = assignment.notes(self.split)
        tasks = [NuScenesTask(token, name) for name, token in scenes.items() if name in names]
        if not tasks:
            raise InputError(path, None, f"no scene of split {self.split!r} found")
        if self.nearest_train:
            notes = (*notes, self._read_training_positions(assignment))
        return TaskListing(tuple(sorted(tasks, key=lambda task: task.scene_id)), notes)

    def _read_training_positions(self, assignment: SplitAssignment) -> str:
        """Read the training split's key-frame positions for `nearest_train_m`; a note."""
        from mapdata.converters.nuscenes.tracks import scene_tracks
        from mapdata.splits.assign import training_split_of
        from mapdata.splits.leakage import is_training_split
        from mapdata.splits.nearest import TrainingPositions

        if is_training_split(self.split):
            return f"nearest_train_m not recorded: {self.split} is a training split"
        train_split = training_split_of(self.split)
        names = set(assignment.splits.get(train_split, ()))
        tracks = [t for t in scene_tracks(self.root, self.version) if t.scene in names]
        self._training = TrainingPositions.of(tracks)
        return f"nearest_train_m against {len(tracks)} scenes of {self.split_set}/{train_split}"

    def worker_init(self) -> None:
        preload_devkit(self.root, self.version)

    def convert_task(
        self, task: NuScenesTask, skip_ids: frozenset[str]
    ) -> list[MapSample | Discard]:
        from mapdata.converters.nuscenes.scene import convert_scene

        nusc = load_devkit(self.root, self.version)
        results = convert_scene(
            nusc, self.root, self.version, self.split, task.scene_id, self.config, skip_ids
        )
        return results if self._training is None else self._training.annotate(results)


CONVERTER = NuScenesConverter
