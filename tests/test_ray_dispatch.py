"""run_conversion's executor dispatch, without needing Ray installed."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.run import RunOptions, run_conversion
from mapdata.run.ray import _Driver
from mapdata.types import GTConfig
from tests.fakes import FakeConverter, FakeTask, ListSink

RAY = RunOptions(executor="ray")


def test_without_ray_the_error_says_how_to_install_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with (
        CacheWriter(tmp_path, GTConfig(), "fake", "val") as writer,
        pytest.raises(ImportError, match=r"pip install 'mapdata\[ray\]'"),
    ):
        run_conversion([FakeTask("s", 1)], FakeConverter(), writer, RAY)


def test_ray_needs_a_cache_writer_because_tasks_write_their_own_shards() -> None:
    with pytest.raises(TypeError, match="needs a CacheWriter"):
        run_conversion([FakeTask("s", 1)], FakeConverter(), ListSink(), RAY)


class RecordingRay:
    """Just enough of the `ray` module for _Driver.stop: refs 'done-*' have finished."""

    def __init__(self) -> None:
        self.cancelled: list[tuple[str, bool]] = []

    def remote(self, function: object) -> RecordingRay:
        return self

    def options(self, **options: object) -> RecordingRay:
        return self

    def cluster_resources(self) -> dict[str, float]:
        return {"CPU": 2.0}

    def wait(self, refs: list[str], num_returns: int, timeout: float) -> tuple[list, list]:
        if timeout == 0:
            return [r for r in refs if r.startswith("done")], [
                r for r in refs if not r.startswith("done")
            ]
        return list(refs), []  # cancelled tasks end

    def cancel(self, ref: str, force: bool) -> None:
        self.cancelled.append((ref, force))


def test_stop_cancels_only_unfinished_tasks_and_never_by_force() -> None:
    # A forced cancel racing a task's reply aborts the driver in Ray 2.61 (docs/ray.md).
    ray = RecordingRay()
    driver = _Driver(ray, [])  # type: ignore[arg-type]
    driver.refs = ["done-a", "running-b", "done-c"]
    driver.reruns = ["running-rerun"]
    assert driver.stop()
    assert ray.cancelled == [("running-b", False), ("running-rerun", False)]
    everything_done = RecordingRay()
    driver = _Driver(everything_done, [])  # type: ignore[arg-type]
    driver.refs = ["done-a"]
    assert driver.stop() and everything_done.cancelled == []
