"""Driver of a conversion on Ray: one Ray task per conversion task, the driver owns the manifest.

Each task writes its own shards into the output directory (a file system every node sees)
under a block of shard indices reserved for it; the driver lists a task's shards in the
manifest, in task (scene) order, only once the task has returned, and saves the manifest
atomically after each task. So an interrupted driver, a killed worker or a retried task can
leave unlisted files behind, never a listed duplicate; unlisted files are deleted before the
first task starts and after the last one ends (docs/ray.md).
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

from mapdata.cache.manifest import MANIFEST_NAME, Manifest
from mapdata.cache.writer import remove_unlisted_files
from mapdata.run.progress import consume, report
from mapdata.run.shards import ShardBlock, ShardJob, ShardOutcome, run_shard_job
from mapdata.run.types import (
    ConversionSummary,
    RunOptions,
    Task,
    TaskConverter,
    TaskFailure,
    tasks_in_order,
)
from mapdata.types import Discard, GTConfig

# Shard indices reserved per task: every attempt of a task (retries, a re-run for --limit)
# takes fresh names from its block, so a generous block costs nothing but longer names.
SHARDS_PER_TASK = 1000
# Ray retries a task whose worker process or node died this many times; exceptions raised by a
# converter are not retried (they are reported as failures: bad input does not heal).
MAX_RETRIES = 3


@runtime_checkable
class ShardSink(Protocol):
    """What the driver needs of the cache writer (mapdata.cache.writer.CacheWriter)."""

    out_dir: Path
    config: GTConfig
    dataset: str
    split: str
    shard_size: int
    row_group_size: int

    @property
    def manifest(self) -> Manifest: ...

    def done_ids_for_scene(self, scene_id: str) -> frozenset[str]: ...

    def discard(self, discard: Discard) -> None: ...

    def flush(self) -> None: ...


def import_ray() -> ModuleType:
    """The ray module, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            "--executor ray needs the optional Ray extra: pip install 'mapdata[ray]'"
        ) from error
    return ray


def _in_flight_limit(ray: ModuleType) -> int:
    """Tasks submitted ahead of the one the driver waits for: twice the cluster's CPUs."""
    return max(2, 2 * int(ray.cluster_resources().get("CPU", 1)))


class _Driver:
    """Submits the jobs with a bounded look-ahead and hands back their outcomes in task order."""

    def __init__(self, ray: ModuleType, jobs: list[ShardJob]) -> None:
        self.ray = ray
        self.jobs = jobs
        self.remote = ray.remote(run_shard_job).options(
            num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False
        )
        self.refs: list[Any] = []  # refs[k] runs jobs[k]
        self.reruns: list[Any] = []
        self.look_ahead = _in_flight_limit(ray)

    def outcome(self, index: int, job: ShardJob | None = None) -> ShardOutcome:
        """Outcome of job `index` (or of `job` run in its place); a lost task is a failure."""
        while len(self.refs) < min(len(self.jobs), index + 1 + self.look_ahead):
            self.refs.append(self.remote.remote(self.jobs[len(self.refs)]))
        if job is None:
            ref = self.refs[index]
        else:
            ref = self.remote.remote(job)
            self.reruns.append(ref)
        scene_id = self.jobs[index].task.scene_id
        try:
            return self.ray.get(ref)
        except self.ray.exceptions.RayError as error:  # worker or node lost beyond retries
            return ShardOutcome(scene_id, failure=TaskFailure(scene_id, str(error), False))

    def stop(self) -> bool:
        """Cancel what is still running and wait for it; True if every task has ended.

        Only unfinished tasks are cancelled, and without force: the task is interrupted in
        its worker and reports back through its normal reply. (A forced cancel marks the task
        failed in the driver at once; when its real reply was already on the way, Ray 2.x
        aborts the driver process on "Tried to complete task that was not pending".)
        """
        refs = self.refs + self.reruns
        if not refs:
            return True
        _, pending = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        for ref in pending:
            self.ray.cancel(ref, force=False)
        if not pending:
            return True
        _, running = self.ray.wait(pending, num_returns=len(pending), timeout=60)
        return not running


def _connect(ray: ModuleType, address: str | None, workers: int) -> bool:
    """Connect to the cluster at `address` (or $RAY_ADDRESS), reuse an initialized Ray, or
    start a local one with `workers` CPUs; True if this call connected (so must disconnect)."""
    if ray.is_initialized():
        return False
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        ray.init(num_cpus=max(1, workers), include_dashboard=False)
    else:
        ray.init(address=address)
    return True


def _jobs(
    ordered: list[Task],
    converter: TaskConverter,
    writer: ShardSink,
    skips: list[frozenset[str]],
    limit: int | None,
) -> list[ShardJob]:
    start = writer.manifest.next_shard_index()
    init_key = hashlib.sha256(pickle.dumps(converter)).hexdigest()
    return [
        ShardJob(
            converter=converter,
            init_key=init_key,
            task=task,
            skip_ids=skip,
            block=ShardBlock(str(writer.out_dir), start + k * SHARDS_PER_TASK, SHARDS_PER_TASK),
            config=writer.config,
            dataset=writer.dataset,
            split=writer.split,
            shard_size=writer.shard_size,
            row_group_size=writer.row_group_size,
            max_samples=limit,
        )
        for k, (task, skip) in enumerate(zip(ordered, skips, strict=True))
    ]


def _refuse_duplicates(outcome: ShardOutcome, listed: set[str], out_dir: Path) -> ShardOutcome:
    """The outcome, or a bad-input failure if it wrote or discarded a sample id that is
    already in the cache (the checks CacheWriter.add and .discard make)."""
    ids = [*outcome.sample_ids, *(d.sample_id for d in outcome.discards)]
    duplicate = next((sample_id for sample_id in ids if sample_id in listed), None)
    if outcome.failure is not None or duplicate is None:
        return outcome
    message = f"{out_dir} [{duplicate}]: sample already written (by another task?)"
    return ShardOutcome(outcome.scene_id, failure=TaskFailure(outcome.scene_id, message, True))


def _outcomes(
    driver: _Driver, summary: ConversionSummary, listed: set[str], writer: ShardSink
) -> Iterator[ShardOutcome]:
    """Outcomes in task order; the task that crosses the limit runs again for exactly what is
    left (its first attempt's shards stay unlisted and are removed at the end)."""
    for index, job in enumerate(driver.jobs):
        outcome = driver.outcome(index)
        remaining = None if job.max_samples is None else job.max_samples - summary.written
        if remaining is not None and len(outcome.sample_ids) > remaining:
            outcome = driver.outcome(index, replace(job, max_samples=remaining))
        yield _refuse_duplicates(outcome, listed, writer.out_dir)


def _stop(driver: _Driver | None) -> bool:
    """Stop the driver's tasks; True if every task has ended. A cluster that went down with
    the interrupt (Ctrl-C reaches a local Ray's processes too) is reported, not raised, so
    the caller's own exit (the interrupt, the summary) is never masked."""
    if driver is None:
        return True
    try:
        return driver.stop()
    except Exception as error:
        report(f"could not stop the Ray tasks cleanly: {error}")
        return False


def run_on_ray(
    tasks: list[Task],
    converter: TaskConverter,
    writer: ShardSink,
    options: RunOptions,
    summary: ConversionSummary,
) -> None:
    """`run_conversion` on Ray: same ordering, resume, limit and failure rules, into `summary`.

    `writer` must be the open CacheWriter of the output directory (it holds the directory's
    lock and the manifest). Without `options.ray_address` and without an initialized Ray, a
    local Ray with `options.workers` CPUs is started for the run and shut down after it. On
    any exit (Ctrl-C included) the unfinished tasks are cancelled and waited for, and once
    every task has ended the files the manifest does not list are deleted.
    """
    if not isinstance(writer, ShardSink):
        raise TypeError(
            f"executor 'ray' needs a CacheWriter (tasks write their own shards), got {writer!r}"
        )
    ray = import_ray()
    writer.flush()
    # Opening the CacheWriter already deleted files its manifest does not list.
    manifest_path = writer.out_dir / MANIFEST_NAME
    ordered = tasks_in_order(tasks)
    skips = [writer.done_ids_for_scene(task.scene_id) for task in ordered]
    summary.already_cached = sum(len(skip) for skip in skips)
    listed: set[str] = set().union(*skips)
    started = _connect(ray, options.ray_address, options.workers)
    driver = None
    try:
        driver = _Driver(ray, _jobs(ordered, converter, writer, skips, options.limit))

        def list_shards(outcome: ShardOutcome) -> None:
            for info in outcome.shards:
                writer.manifest.add_shard(info)
            for discard in outcome.discards:
                writer.discard(discard)
                summary.discarded[discard.reason] += 1
            writer.manifest.save(manifest_path)
            listed.update(outcome.sample_ids)
            summary.written += len(outcome.sample_ids)

        consume(_outcomes(driver, summary, listed, writer), list_shards, summary, options)
    finally:
        ended = _stop(driver)
        if ended:  # no task can still write: files the manifest does not list are garbage
            for name in remove_unlisted_files(writer.out_dir, writer.manifest):
                why = "written by a failed, killed, superseded or interrupted attempt"
                report(f"removed {name}: {why}")
        if started:
            ray.shutdown()
