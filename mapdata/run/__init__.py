"""The conversion runner: a dataset converter's tasks, run locally or on Ray, into a sink.

`run_conversion(tasks, converter, sink, options)` owns parallelism, ordering, resume (cached
ids are handed to each task as `skip_ids`), failure isolation, the sample limit and the
end-of-run summary; the dataset converter (a TaskConverter) only converts one task.
The names below load on first use, so `mapdata.run.types` alone loads no runner (nor tqdm).
"""

from __future__ import annotations

import importlib
from typing import Any

_RUNNER = {"ConversionInterrupted", "run_conversion"}
_TYPES = {
    "ConversionSummary",
    "Result",
    "RunOptions",
    "SampleSink",
    "Task",
    "TaskConverter",
    "TaskFailure",
}


def __getattr__(name: str) -> Any:
    if name in _RUNNER or name in _TYPES:
        module = "mapdata.run.runner" if name in _RUNNER else "mapdata.run.types"
        return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module 'mapdata.run' has no attribute {name!r}")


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
