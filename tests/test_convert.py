"""The conversion runner: order, resume hand-off, failure isolation, limits, process pool."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mapdata.run import ConversionInterrupted, RunOptions, run_conversion
from mapdata.types import MapSample
from tests.fakes import FakeConverter, FakeTask, ListSink, Result


def test_writes_in_scene_then_time_order_and_counts_discards() -> None:
    sink = ListSink()
    tasks = [FakeTask("b", 5), FakeTask("a", 5)]
    summary = run_conversion(tasks, FakeConverter(), sink, RunOptions())
    keys = [(s.scene_id, s.timestamp_ns) for s in sink.samples]
    assert keys == sorted(keys) and len(keys) == 8
    assert summary.written == 8 and summary.discarded == {"missing_camera": 2}
    assert summary.exit_code == 0
    assert "wrote 8 samples" in summary.line() and "missing_camera: 2" in summary.line()


def test_resume_passes_cached_ids_and_counts_them() -> None:
    sink = ListSink({"a": frozenset({"a/000", "a/002"})})
    summary = run_conversion([FakeTask("a", 5)], FakeConverter(), sink, RunOptions())
    assert [s.sample_id for s in sink.samples] == ["a/003", "a/004"]
    assert summary.already_cached == 2


@pytest.mark.parametrize(("fail", "code"), [("input", 2), ("bug", 1)])
def test_a_failing_task_is_reported_on_stderr_and_the_others_still_land(
    fail: str, code: int, capsys: pytest.CaptureFixture[str]
) -> None:
    sink = ListSink()
    tasks = [FakeTask("a", 3), FakeTask("b", 3, fail=fail), FakeTask("c", 3)]
    summary = run_conversion(tasks, FakeConverter(), sink, RunOptions())
    assert [s.scene_id for s in sink.samples] == ["a", "a", "c", "c"]
    assert len(summary.failures) == 1 and summary.failures[0].scene_id == "b"
    assert summary.exit_code == code
    if fail == "input":
        assert "/data/b/map.json [b]: malformed JSON" in summary.failures[0].message
    else:
        assert "RuntimeError: boom" in summary.failures[0].message
    captured = capsys.readouterr()
    assert "FAILED b:" in captured.err and "FAILED" not in captured.out


def test_limit_stops_after_that_many_new_samples() -> None:
    sink = ListSink()
    tasks = [FakeTask("a", 5), FakeTask("b", 5)]
    summary = run_conversion(tasks, FakeConverter(), sink, RunOptions(limit=3))
    assert summary.written == 3 and len(sink.samples) == 3


@pytest.mark.parametrize(
    ("options", "text"),
    [
        ({"workers": 0}, "workers must be >= 1"),
        ({"limit": 0}, "limit must be >= 1"),
        ({"executor": "dask"}, "unknown executor 'dask'"),
    ],
)
def test_run_options_refuse_values_that_cannot_run(options: dict, text: str) -> None:
    with pytest.raises(ValueError, match=text):
        RunOptions(**options)


def test_worker_init_runs_before_the_tasks_in_process(tmp_path: Path) -> None:
    log = tmp_path / "inits.txt"
    summary = run_conversion(
        [FakeTask("a", 3), FakeTask("b", 3)], FakeConverter(str(log)), ListSink(), RunOptions()
    )
    assert summary.exit_code == 0 and len(log.read_text().split()) == 1


@pytest.mark.slow
def test_process_pool_gives_the_same_result_as_in_process(tmp_path: Path) -> None:
    tasks = [FakeTask(name, 4) for name in "dcba"]
    local, pooled = ListSink(), ListSink()
    log = tmp_path / "inits.txt"
    run_conversion(tasks, FakeConverter(), local, RunOptions(workers=1))
    summary = run_conversion(tasks, FakeConverter(str(log)), pooled, RunOptions(workers=2))
    assert summary.exit_code == 0
    pids = log.read_text().split()  # worker_init once per worker process, never per task
    assert len(set(pids)) == len(pids) and 1 <= len(pids) <= 2
    assert [s.sample_id for s in pooled.samples] == [s.sample_id for s in local.samples]
    for a, b in zip(local.samples, pooled.samples, strict=True):
        assert np.array_equal(a.instance_points, b.instance_points)
        assert np.array_equal(a.mask, b.mask)


@dataclass(frozen=True)
class InterruptedAt(FakeConverter):
    """Ctrl-C arrives while task `at` converts."""

    at: str = ""

    def convert_task(self, task: FakeTask, skip_ids: frozenset[str]) -> list[Result]:
        if task.scene_id == self.at:
            raise KeyboardInterrupt
        return super().convert_task(task, skip_ids)


def test_ctrl_c_raises_with_the_summary_of_what_was_written() -> None:
    sink = ListSink()
    tasks = [FakeTask("a", 3), FakeTask("b", 3), FakeTask("c", 3)]
    with pytest.raises(ConversionInterrupted) as caught:
        run_conversion(tasks, InterruptedAt(at="b"), sink, RunOptions())
    summary = caught.value.summary
    assert isinstance(caught.value, KeyboardInterrupt)
    assert summary.interrupted and summary.exit_code == 130
    assert summary.written == len(sink.samples) == 2
    assert summary.line().startswith("interrupted: wrote 2 samples")
    assert summary.line().endswith("rerun to resume")


class InterruptingSink(ListSink):
    """Ctrl-C (a real SIGINT to this process) arrives while the second sample is added."""

    def __init__(self) -> None:
        super().__init__()
        self.completed: list[str] = []

    def add(self, sample: MapSample) -> None:
        self.samples.append(sample)
        if len(self.samples) == 2:
            os.kill(os.getpid(), signal.SIGINT)
        self.completed.append(sample.sample_id)


def test_ctrl_c_while_an_outcome_is_written_waits_for_it_to_complete() -> None:
    sink = InterruptingSink()
    tasks = [FakeTask("a", 4), FakeTask("b", 4)]
    with pytest.raises(ConversionInterrupted) as caught:
        run_conversion(tasks, FakeConverter(), sink, RunOptions())
    # All of task a (3 samples) was written, each add ran to its end; task b never started.
    assert sink.completed == ["a/000", "a/002", "a/003"] == [s.sample_id for s in sink.samples]
    assert caught.value.summary.written == 3
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_summary_reports_start_up_and_conversion_apart() -> None:
    from mapdata.run import ConversionSummary

    summary = ConversionSummary(written=10, tasks=1, seconds=5.0)
    summary.startup_seconds, summary.conversion_seconds = 4.0, 0.5
    line = summary.line()
    assert "4.5 s (start-up 4.0 s, conversion 0.5 s)" in line
    assert line.endswith(", 20.0 samples/s")  # the loop's rate, not 10 / 5.0 = 2.0


@dataclass(frozen=True)
class SlowStartConverter(FakeConverter):
    """A converter whose worker_init takes 0.3 s, as loading a devkit does."""

    def worker_init(self) -> None:
        import time

        time.sleep(0.3)


def test_worker_start_up_counts_as_start_up_not_conversion() -> None:
    import time

    started = time.time()
    summary = run_conversion(
        [FakeTask("a", 4)], SlowStartConverter(), ListSink(), RunOptions(started=started)
    )
    assert summary.startup_seconds is not None and summary.conversion_seconds is not None
    assert summary.startup_seconds >= 0.3  # the sleep is before the first task starts
    assert summary.startup_seconds + summary.conversion_seconds <= time.time() - started
    rate = summary.written / summary.conversion_seconds
    assert summary.line().endswith(f", {rate:.1f} samples/s")
