"""The conversion runner: a dataset converter's tasks, run locally or on Ray, into a sink.

`run_conversion(tasks, converter, sink, options)` owns parallelism, ordering, resume (cached
ids are handed to each task as `skip_ids`), failure isolation, the sample limit and the
end-of-run summary; the dataset converter (a TaskConverter) only converts one task.
"""

from __future__ import annotations

from mapdata.run.runner import ConversionInterrupted, run_conversion
from mapdata.run.types import (
    ConversionSummary,
    Result,
    RunOptions,
    SampleSink,
    Task,
    TaskConverter,
    TaskFailure,
)

__all__ = [
    "ConversionInterrupted",
    "ConversionSummary",
    "Result",
    "RunOptions",
    "SampleSink",
    "Task",
    "TaskConverter",
    "TaskFailure",
    "run_conversion",
]
