"""Ctrl-C during a training run: stop between steps, so the checkpoint written then holds
whole steps (an optimizer step cut halfway would leave half-updated weights and moments), and
say in one line where the run stands."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Any


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the run after `step` of `total` steps; `checkpoint` holds step
    `checkpoint_step` (None: no checkpoint was written yet)."""

    def __init__(
        self,
        step: int,
        total: int,
        checkpoint: Path,
        checkpoint_step: int | None,
        validating: bool,
    ) -> None:
        super().__init__(f"interrupted at step {step}")
        self.step, self.total = step, total
        self.checkpoint, self.checkpoint_step = checkpoint, checkpoint_step
        self.validating = validating

    def line(self) -> str:
        """What the command prints: where the run stopped and how to go on."""
        where = f"interrupted at step {self.step} of {self.total}"
        if self.validating:
            where += f" while validating step {self.step}"
        if self.checkpoint_step is None:
            return f"{where}; no checkpoint written yet; rerun the same command to start again"
        then = f" (it validates step {self.step} first)" if self.validating else ""
        return (
            f"{where}; checkpoint {self.checkpoint} holds step {self.checkpoint_step}; "
            f"rerun with --resume to continue{then}"
        )


class StepInterrupts:
    """Ctrl-C (SIGINT) during a run: a training step in progress is finished first (`check`
    then raises KeyboardInterrupt between steps, where the state is whole); while
    `immediate` (validating) or at a second Ctrl-C it raises at once. Only the main thread
    gets signals; elsewhere, or where SIGINT is ignored, this installs nothing."""

    def __init__(self) -> None:
        self.requested = False
        self.immediate = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> StepInterrupts:
        ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN  # e.g. a `nohup ... &` job
        if threading.current_thread() is threading.main_thread() and not ignored:
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            previous = self._previous
            signal.signal(
                signal.SIGINT, signal.default_int_handler if previous is None else previous
            )
            self._installed = False

    def _handle(self, signum: int, frame: object) -> None:
        if self.immediate or self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt
