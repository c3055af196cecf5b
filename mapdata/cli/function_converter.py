"""Transitional: today's function-style converters (convert_fn + initializer) as a
CacheConverter object, until branch `layout` gives each dataset its DatasetConverter class."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mapdata.run import Result, Task


@dataclass(frozen=True)
class FunctionConverter:
    """A picklable converter made of module-level functions (sent to workers by reference)."""

    name: str
    devkit_versions: dict[str, str]
    convert_fn: Callable[[Any, frozenset[str]], list[Result]]
    initializer: Callable[..., None] | None = None
    initargs: tuple[Any, ...] = ()

    def versions(self) -> dict[str, str]:
        return dict(self.devkit_versions)

    def convert_task(self, task: Task, skip_ids: frozenset[str]) -> list[Result]:
        return self.convert_fn(task, skip_ids)

    def worker_init(self) -> None:
        if self.initializer is not None:
            self.initializer(*self.initargs)
