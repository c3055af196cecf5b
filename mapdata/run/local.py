"""The local executor: tasks in this process (one worker) or a pool of spawned processes.

Workers ignore SIGINT: on Ctrl-C the driver alone is interrupted, terminates the pool (no
worker outlives the run) and the samples written so far stay in the cache.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass

from mapdata.run.progress import consume
from mapdata.run.types import (
    ConversionSummary,
    Result,
    RunOptions,
    SampleSink,
    Task,
    TaskConverter,
    TaskFailure,
    failure_of,
    tasks_in_order,
)
from mapdata.types import Discard


@dataclass(frozen=True)
class LocalOutcome:
    """A finished task: its results in the converter's order, or its failure."""

    scene_id: str
    results: list[Result]
    failure: TaskFailure | None
    started: float | None = None  # time.time() when the task began (the worker was ready)


def convert_one(converter: TaskConverter, task: Task, skip_ids: frozenset[str]) -> LocalOutcome:
    """Convert one task; its error becomes a reported failure, not a crash."""
    started = time.time()
    try:
        return LocalOutcome(task.scene_id, converter.convert_task(task, skip_ids), None, started)
    except Exception as error:
        return LocalOutcome(task.scene_id, [], failure_of(task.scene_id, error), started)


# The converter of this pool worker process, set once by _start_worker.
_worker: dict[str, TaskConverter] = {}


def _start_worker(converter: TaskConverter) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    converter.worker_init()
    _worker["converter"] = converter


def _convert_in_worker(job: tuple[Task, frozenset[str]]) -> LocalOutcome:
    return convert_one(_worker["converter"], *job)


def _outcomes(
    converter: TaskConverter, jobs: list[tuple[Task, frozenset[str]]], workers: int
) -> Iterator[LocalOutcome]:
    if workers <= 1 or len(jobs) <= 1:
        converter.worker_init()
        for task, skip in jobs:
            yield convert_one(converter, task, skip)
        return
    context = multiprocessing.get_context("spawn")
    pool = context.Pool(min(workers, len(jobs)), _start_worker, (converter,))
    try:
        yield from pool.imap(_convert_in_worker, jobs)
    finally:
        # Every result is in (or no longer wanted: Ctrl-C, --limit): end the workers now.
        pool.terminate()
        pool.join()


def run_local(
    tasks: list[Task],
    converter: TaskConverter,
    sink: SampleSink,
    options: RunOptions,
    summary: ConversionSummary,
) -> None:
    """Convert `tasks` and write their results into `sink` in scene order, into `summary`."""
    ordered = tasks_in_order(tasks)
    jobs = []
    for task in ordered:
        skip = sink.done_ids_for_scene(task.scene_id)
        summary.already_cached += len(skip)
        jobs.append((task, skip))

    def write(outcome: LocalOutcome) -> None:
        for result in outcome.results:
            if isinstance(result, Discard):
                sink.discard(result)
                summary.discarded[result.reason] += 1
            elif options.limit is None or summary.written < options.limit:
                sink.add(result)
                summary.written += 1

    with closing(_outcomes(converter, jobs, options.workers)) as outcomes:
        consume(outcomes, write, summary, options)
