"""The interface every dataset converter implements, so the CLIs and the runner stay generic.

A converter object holds its GTConfig and source options, is picklable (it travels to worker
processes and Ray tasks), lists its tasks (one per scene or log) and turns one task into
samples and counted discards. `worker_init` runs once per worker process (load a devkit once).
"""

from __future__ import annotations

import argparse
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Self

from mapdata.run.types import Result, Task
from mapdata.types import GTConfig


@dataclass(frozen=True)
class TaskListing:
    """The tasks of a split, lines for the summary (left-out logs, counted and named), and
    the dataset root the samples' file paths are relative to (recorded in the manifest)."""

    tasks: tuple[Task, ...]
    notes: tuple[str, ...] = ()
    dataset_root: str | None = None


class DatasetConverter(ABC):
    """One dataset's converter: options, task listing, conversion of one task.

    Satisfies the runner's `mapdata.run.TaskConverter` (convert_task, worker_init).
    """

    name: str  # the manifest's `dataset`
    default_origin: str = "ego"  # default of the shared --origin option

    def __init__(self, config: GTConfig) -> None:
        self.config = config

    @classmethod
    @abstractmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """Add the dataset-specific options (--root, --split and the like) to a parser."""

    @classmethod
    @abstractmethod
    def from_args(cls, args: argparse.Namespace, config: GTConfig) -> Self:
        """The converter the parsed options describe; ValueError or InputError when bad."""

    @abstractmethod
    def versions(self) -> dict[str, str]:
        """Devkit versions, recorded in the manifest."""

    @abstractmethod
    def source_options(self) -> dict[str, str | int | float | bool]:
        """Options besides GTConfig that change which samples exist or what they hold."""

    @abstractmethod
    def list_tasks(self) -> TaskListing:
        """The tasks of the split, sorted by scene id; InputError when there are none."""

    @abstractmethod
    def convert_task(self, task: Task, skip_ids: frozenset[str]) -> list[Result]:
        """The samples (and discards) of one task sorted by timestamp, except `skip_ids`."""

    def worker_init(self) -> None:  # noqa: B027 (a no-op by default, by design)
        """Once per worker process, before its first task; must not raise."""
