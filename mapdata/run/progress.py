"""The one progress/summary loop both executors share: count outcomes, report failures on
stderr, stop at the sample limit."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Protocol, TypeVar

from tqdm import tqdm

from mapdata.run.types import ConversionSummary, RunOptions, TaskFailure


class Outcome(Protocol):
    """What a finished task reports: its scene and, if it failed, why."""

    @property
    def scene_id(self) -> str: ...

    @property
    def failure(self) -> TaskFailure | None: ...


def task_started(outcome: object) -> float | None:
    """When the outcome's task began converting (time.time()), where the executor says."""
    started = getattr(outcome, "started", None)
    return started if isinstance(started, float) else None


OutcomeT = TypeVar("OutcomeT", bound=Outcome)


def report(message: str) -> None:
    """One line on stderr, above the progress bar."""
    tqdm.write(message, file=sys.stderr)


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold Ctrl-C while the block runs and raise it (KeyboardInterrupt) once it is done, so
    that an interrupt never lands halfway through writing an outcome (a shard written but
    not yet listed, a buffer flushed but not yet cleared). Only the main thread gets signals;
    elsewhere this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler if previous is None else previous)
    if caught:
        raise KeyboardInterrupt


def consume(
    outcomes: Iterable[OutcomeT],
    apply: Callable[[OutcomeT], None],
    summary: ConversionSummary,
    options: RunOptions,
) -> None:
    """Feed each successful outcome, in order, to `apply` (which writes it and counts
    `summary.written`); record and report failures; stop once `options.limit` samples are
    written. An exception ends the loop as it is; Ctrl-C waits until the outcome being
    written is complete."""
    progress = tqdm(total=summary.tasks, desc=options.desc, unit="task", dynamic_ncols=True)
    try:
        for outcome in outcomes:
            progress.update(1)
            started = task_started(outcome)
            if started is not None and (
                summary.first_task_started is None or started < summary.first_task_started
            ):
                summary.first_task_started = started
            if outcome.failure is not None:
                summary.failures.append(outcome.failure)
                report(f"FAILED {outcome.scene_id}: {outcome.failure.message}")
                continue
            with interrupts_deferred():
                apply(outcome)
            progress.set_postfix(samples=summary.written)
            if options.limit is not None and summary.written >= options.limit:
                break
    finally:
        progress.close()
