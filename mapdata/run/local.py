"""The local executor: tasks in this process (one worker) or a pool of spawned processes.

Workers ignore SIGINT: on Ctrl-C the driver alone is interrupted, terminates the pool (no
worker outlives the run) and the samples written so far stay in the cache. For a sink that
takes tables (a TableSink: the CacheWriter), each task's samples are encoded into one table
where they are converted, so the driver unpickles a few buffers per task and only writes.
"""

from __future__ import annotations

import multiprocessing
import signal
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass
from typing import Any

from mapdata.errors import InputError
from mapdata.run.progress import consume
from mapdata.run.types import (
    ConversionSummary,
    Result,
    RunOptions,
    SampleEncoder,
    SampleSink,
    TableSink,
    Task,
    TaskConverter,
    TaskFailure,
    failure_of,
    tasks_in_order,
)
from mapdata.types import Discard, MapSample


@dataclass(frozen=True)
class LocalOutcome:
    """A finished task: its results in the converter's order, or its failure. With an
    encoder, `table` holds the task's samples in that order and `results` its discards only
    (unless the encoder refused a sample: then `results` is all of them, as without one, and
    the sink names the problem)."""

    scene_id: str
    results: list[Result]
    failure: TaskFailure | None
    started: float | None = None  # time.time() when the task began (the worker was ready)
    table: Any = None  # the encoder's table of the task's samples, or None


def convert_one(
    converter: TaskConverter,
    task: Task,
    skip_ids: frozenset[str],
    encoder: SampleEncoder | None = None,
) -> LocalOutcome:
    """Convert one task (and encode its samples); its error becomes a reported failure, not
    a crash."""
    started = time.time()
    try:
        results = converter.convert_task(task, skip_ids)
    except Exception as error:
        return LocalOutcome(task.scene_id, [], failure_of(task.scene_id, error), started)
    if encoder is None:
        return LocalOutcome(task.scene_id, results, None, started)
    samples = [r for r in results if isinstance(r, MapSample)]
    discards = [r for r in results if isinstance(r, Discard)]
    try:
        table = encoder.encode(samples, {d.sample_id for d in discards})
    except InputError:  # the sink refuses these samples one by one, naming the problem
        return LocalOutcome(task.scene_id, results, None, started)
    return LocalOutcome(task.scene_id, list(discards), None, started, table)


# The converter and encoder of this pool worker process, set once by _start_worker.
_worker: dict[str, Any] = {}


def _start_worker(converter: TaskConverter, encoder: SampleEncoder | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    converter.worker_init()
    _worker["converter"] = converter
    _worker["encoder"] = encoder


def _convert_in_worker(job: tuple[Task, frozenset[str]]) -> LocalOutcome:
    return convert_one(_worker["converter"], *job, _worker["encoder"])


def _outcomes(
    converter: TaskConverter,
    jobs: list[tuple[Task, frozenset[str]]],
    workers: int,
    encoder: SampleEncoder | None,
) -> Iterator[LocalOutcome]:
    if workers <= 1 or len(jobs) <= 1:
        converter.worker_init()
        for task, skip in jobs:
            yield convert_one(converter, task, skip, encoder)
        return
    context = multiprocessing.get_context("spawn")
    pool = context.Pool(min(workers, len(jobs)), _start_worker, (converter, encoder))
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

    table_sink = sink if isinstance(sink, TableSink) else None
    encoder = table_sink.table_encoder() if table_sink is not None else None

    def write(outcome: LocalOutcome) -> None:
        for result in outcome.results:
            if isinstance(result, Discard):
                sink.discard(result)
                summary.discarded[result.reason] += 1
            elif options.limit is None or summary.written < options.limit:
                sink.add(result)
                summary.written += 1
        if outcome.table is not None and table_sink is not None:
            rows = outcome.table.num_rows
            if options.limit is not None:
                rows = min(rows, options.limit - summary.written)
            if rows > 0:
                table_sink.add_table(outcome.table.slice(0, rows))
                summary.written += rows

    with closing(_outcomes(converter, jobs, options.workers, encoder)) as outcomes:
        consume(outcomes, write, summary, options)
