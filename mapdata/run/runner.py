"""`run_conversion`: the entry point that picks the executor and times the run."""

from __future__ import annotations

import time
from collections.abc import Sequence

from mapdata.run.local import run_local
from mapdata.run.types import ConversionSummary, RunOptions, SampleSink, Task, TaskConverter


class ConversionInterrupted(KeyboardInterrupt):
    """Ctrl-C during a conversion, after the workers were stopped; `summary` says what was
    written (those samples stay in the sink)."""

    def __init__(self, summary: ConversionSummary) -> None:
        super().__init__("conversion interrupted")
        self.summary = summary


def run_conversion(
    tasks: Sequence[Task],
    converter: TaskConverter,
    sink: SampleSink,
    options: RunOptions,
) -> ConversionSummary:
    """Convert every task and write its samples in scene order; never lose finished work.

    Samples already in the cache (per the sink) are passed to the task as `skip_ids`. A
    failing task is reported (stderr) and counted; the others go on. `options.limit` stops
    after that many newly written samples. Local workers are spawned processes, each calling
    `converter.worker_init()` once. `options.executor="ray"` runs the tasks on Ray, each task
    writing its own shards (mapdata.run.ray; the sink must be a CacheWriter).

    Ctrl-C stops the workers (pool terminated, Ray tasks cancelled, a Ray started here shut
    down) and raises ConversionInterrupted, a KeyboardInterrupt carrying the partial summary.
    """
    start = time.perf_counter()
    process_start = options.started if options.started is not None else time.time()
    summary = ConversionSummary(tasks=len(tasks))
    try:
        if options.executor == "ray":
            from mapdata.run.ray import run_on_ray  # Ray is optional: imported only when used

            run_on_ray(list(tasks), converter, sink, options, summary)  # type: ignore[arg-type]
        else:
            run_local(list(tasks), converter, sink, options, summary)
    except KeyboardInterrupt as interrupt:
        summary.interrupted = True
        raise ConversionInterrupted(summary) from interrupt
    finally:
        summary.seconds = time.perf_counter() - start
        if summary.first_task_started is not None:
            ended = time.time()
            first = max(summary.first_task_started, process_start)
            summary.startup_seconds = first - process_start
            summary.conversion_seconds = max(ended - first, 0.0)
    return summary
