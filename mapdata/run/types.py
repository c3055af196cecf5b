"""The runner's vocabulary: tasks, converters, sinks, options, failures and the run summary.

Dataset-agnostic: a converter (TaskConverter) turns one picklable task (whatever unit its
dataset converts at once: an AV2 log, a nuScenes scene) into samples and discards; the runner
(mapdata.run.run_conversion) owns parallelism, ordering, resume, failure isolation and the
end-of-run summary, and feeds a sink (a CacheWriter).
"""

from __future__ import annotations

import traceback
from collections import Counter
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

from mapdata.errors import InputError
from mapdata.types import Discard, MapSample

Result = MapSample | Discard
EXECUTORS = ("local", "ray")
# Exit code of a run stopped by Ctrl-C (128 + SIGINT), as shells report it.
INTERRUPTED_EXIT_CODE = 130


class Task(Protocol):
    """A unit of conversion work with the scene it belongs to (tasks run in scene_id order)."""

    @property
    def scene_id(self) -> str: ...


class TaskConverter(Protocol):
    """What the runner needs of a dataset converter; picklable (sent to spawned workers and
    Ray tasks)."""

    def convert_task(self, task: Task, skip_ids: frozenset[str]) -> list[Result]:
        """The task's samples and discards, leaving out the ids in `skip_ids` (cached)."""
        ...

    def worker_init(self) -> None:
        """Run once per worker process before its first task (load a devkit into a
        process-level cache); may do nothing."""
        ...


class SampleSink(Protocol):
    """What the runner needs of a cache writer (mapdata.cache.writer.CacheWriter)."""

    def done_ids_for_scene(self, scene_id: str) -> frozenset[str]: ...

    def add(self, sample: MapSample) -> None: ...

    def discard(self, discard: Discard) -> None: ...


class SampleEncoder(Protocol):
    """Turns a task's samples into the rows a TableSink takes, in the worker (picklable)."""

    def encode(self, samples: Sequence[MapSample], discarded: Collection[str] = ()) -> Any:
        """The samples as one table (InputError for a sample the sink would refuse)."""
        ...


@runtime_checkable
class TableSink(SampleSink, Protocol):
    """A sink that also takes a task's samples as one table encoded in the worker (the
    CacheWriter): the local executor sends tables instead of MapSamples to such a sink."""

    def table_encoder(self) -> SampleEncoder: ...

    def add_table(self, table: Any) -> None: ...


@dataclass(frozen=True)
class RunOptions:
    """How to run: `workers` processes (or Ray CPUs of a local Ray), stop after `limit` new
    samples, progress bar label `desc`, `executor` "local" or "ray" (at `ray_address`).
    `started` (time.time()) is where the summary's start-up begins: a console script passes
    its process start; None is the start of `run_conversion`."""

    workers: int = 1
    limit: int | None = None
    desc: str = "converting"
    executor: str = "local"
    ray_address: str | None = None
    started: float | None = None

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"limit must be >= 1 or None, got {self.limit}")
        if self.executor not in EXECUTORS:
            raise ValueError(f"unknown executor {self.executor!r}: want 'local' or 'ray'")


@dataclass
class TaskFailure:
    """A task that could not be converted; bad input (InputError) or an unexpected error."""

    scene_id: str
    message: str
    bad_input: bool


def failure_of(scene_id: str, error: Exception) -> TaskFailure:
    """The failure record of a task that raised: bad input by its message, a bug with its
    traceback (reported, and the other tasks go on)."""
    if isinstance(error, InputError):
        return TaskFailure(scene_id, str(error), True)
    detail = "".join(traceback.format_exception(error)).strip()
    return TaskFailure(scene_id, detail, False)


def sample_order(sample: MapSample) -> tuple[str, int, str]:
    """Sort key of samples in a cache: scene, then time, then id (a total order)."""
    return (sample.scene_id, int(sample.timestamp_ns), sample.sample_id)


T = TypeVar("T", bound=Task)


def tasks_in_order(tasks: Sequence[T]) -> list[T]:
    """Tasks in the order both executors run and list them: by scene_id."""
    return sorted(tasks, key=lambda t: t.scene_id)


@dataclass
class ConversionSummary:
    """Counts of one run, for the summary line and the exit code."""

    written: int = 0
    already_cached: int = 0
    discarded: Counter[str] = field(default_factory=Counter)
    failures: list[TaskFailure] = field(default_factory=list)
    tasks: int = 0
    seconds: float = 0.0
    interrupted: bool = False
    # Wall-clock time (time.time()) the first task began converting (a worker ready: devkit
    # loaded), None before any did; start-up is the time before it, conversion the time after.
    first_task_started: float | None = None
    startup_seconds: float | None = None
    conversion_seconds: float | None = None

    @property
    def exit_code(self) -> int:
        """130 interrupted; 1 if some task failed unexpectedly; 2 if some task had bad input;
        0 done."""
        if self.interrupted:
            return INTERRUPTED_EXIT_CODE
        if any(not f.bad_input for f in self.failures):
            return 1
        return 2 if self.failures else 0

    def line(self) -> str:
        """The summary; its last samples/s figure is the conversion rate (start-up excluded)."""
        discards = ", ".join(f"{k}: {v}" for k, v in sorted(self.discarded.items())) or "none"
        if self.startup_seconds is None or self.conversion_seconds is None:
            rate = self.written / self.seconds if self.seconds > 0 else 0.0
            timing = f"{self.seconds:.1f} s"
        else:
            total = self.conversion_seconds
            rate = self.written / total if total > 0 else 0.0
            timing = (
                f"{self.startup_seconds + total:.1f} s (start-up {self.startup_seconds:.1f} s, "
                f"conversion {total:.1f} s)"
            )
        counts = (
            f"wrote {self.written} samples ({self.already_cached} already cached), "
            f"discarded {sum(self.discarded.values())} ({discards}), "
            f"failed {len(self.failures)}/{self.tasks} tasks, "
            f"{timing}, {rate:.1f} samples/s"
        )
        if self.interrupted:
            return f"interrupted: {counts}; the written samples are kept, rerun to resume"
        return counts
