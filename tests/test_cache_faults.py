"""Flush and close are transactions: an exception at any write, fsync or rename of a run
leaves every sample listed at most once, and a rerun completes the cache (issue 14, item 1).

Each test fails the n-th call of one I/O call site, for every n the run makes, instead of
interrupting at random times.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import pyarrow.parquet as pq
import pytest

import mapdata.cache.manifest
from mapdata.cache.reader import MapCache
from mapdata.cache.synthetic import synthetic_samples
from mapdata.cache.verify import verify_cache
from mapdata.cache.writer import CacheWriter
from mapdata.types import GTConfig, MapSample

CONFIG = GTConfig()
NUM_SAMPLES = 20
SHARD_SIZE = 10
# The call sites every shard and manifest write goes through (mapdata.cache.durable).
SITES: dict[str, tuple[ModuleType, str]] = {
    "fsync": (os, "fsync"),
    "replace": (os, "replace"),
    "link": (os, "link"),
    "rename": (os, "rename"),
    "os.write": (os, "write"),
    "parquet.write_table": (pq, "write_table"),
}


def _enospc() -> BaseException:
    return OSError(errno.ENOSPC, "No space left on device (injected)")


ERRORS: dict[str, Callable[[], BaseException]] = {
    "KeyboardInterrupt": KeyboardInterrupt,
    "ENOSPC": _enospc,
}


@pytest.fixture(scope="module")
def samples() -> list[MapSample]:
    return synthetic_samples(NUM_SAMPLES, CONFIG, samples_per_scene=7, counts=(2, 1, 1))


class Fault:
    """Wraps one call site: counts its calls and raises on the n-th (or from the n-th on,
    when `persistent`), before or after the real call."""

    def __init__(
        self,
        site: str,
        fail_at: int | None = None,
        when: str = "before",
        error: Callable[[], BaseException] = KeyboardInterrupt,
        persistent: bool = False,
    ) -> None:
        self.module, self.name = SITES[site]
        self.fail_at, self.when, self.error, self.persistent = fail_at, when, error, persistent
        self.calls = 0

    def _hit(self) -> bool:
        if self.fail_at is None:
            return False
        return self.calls == self.fail_at or (self.persistent and self.calls > self.fail_at)

    @contextmanager
    def active(self, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
        original = getattr(self.module, self.name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            self.calls += 1
            hit = self._hit()
            if hit and self.when == "before":
                raise self.error()
            result = original(*args, **kwargs)
            if hit and self.when == "after":
                raise self.error()
            return result

        with monkeypatch.context() as patch:
            patch.setattr(self.module, self.name, wrapper)
            yield


def _no_hard_links(monkeypatch: pytest.MonkeyPatch) -> None:
    """A file system without hard links: the shard is published by rename instead."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise OSError(errno.EPERM, "hard links not supported (injected)")

    monkeypatch.setattr(os, "link", refuse)


def _write_run(out: Path, samples: list[MapSample], fault: Fault, mp: pytest.MonkeyPatch) -> None:
    """Open a writer, then (with the fault active) add every sample and close."""
    writer = CacheWriter(out, CONFIG, "synthetic", "val", shard_size=SHARD_SIZE, row_group_size=4)
    with fault.active(mp), writer:
        for sample in samples:
            writer.add(sample)


def _listed_ids(out: Path) -> list[str]:
    """Every sample id the manifest lists (MapCache refuses an id listed twice)."""
    return MapCache(out).sample_ids


def _assert_sound_and_rerun_completes(out: Path, samples: list[MapSample], case: str) -> None:
    all_ids = {s.sample_id for s in samples}
    listed = _listed_ids(out)
    assert len(listed) == len(set(listed)), case
    assert set(listed) <= all_ids, case
    report = verify_cache(out)
    assert report.ok, (case, report.problems)
    with CacheWriter(out, CONFIG, "synthetic", "val", shard_size=SHARD_SIZE) as writer:
        for sample in samples:
            writer.add(sample)
    summary = writer.close()
    assert summary.skipped == len(listed), case
    assert summary.written + summary.skipped == NUM_SAMPLES, case
    assert sorted(_listed_ids(out)) == sorted(all_ids), case
    assert verify_cache(out).ok, case


def _count_calls(site: str, tmp: Path, samples: list[MapSample], mp: pytest.MonkeyPatch) -> int:
    counter = Fault(site)
    _write_run(tmp / "count", samples, counter, mp)
    assert sorted(_listed_ids(tmp / "count")) == sorted(s.sample_id for s in samples)
    return counter.calls


def _enumerate_faults(
    site: str,
    when: str,
    error: str,
    persistent: bool,
    tmp_path: Path,
    samples: list[MapSample],
    monkeypatch: pytest.MonkeyPatch,
) -> int:
    total = _count_calls(site, tmp_path, samples, monkeypatch)
    for fail_at in range(1, total + 1):
        case = f"{error} {when} call {fail_at}/{total} of {site} (persistent={persistent})"
        out = tmp_path / f"run-{fail_at}"
        fault = Fault(site, fail_at, when, ERRORS[error], persistent)
        with pytest.raises((KeyboardInterrupt, OSError)):
            _write_run(out, samples, fault, monkeypatch)
        assert fault.calls >= fail_at, case
        _assert_sound_and_rerun_completes(out, samples, case)
    return total


@pytest.mark.parametrize("error", sorted(ERRORS))
@pytest.mark.parametrize("when", ["before", "after"])
@pytest.mark.parametrize("site", ["fsync", "replace", "link", "os.write", "parquet.write_table"])
def test_a_fault_at_any_call_of_a_run_lists_every_sample_at_most_once(
    site: str,
    when: str,
    error: str,
    tmp_path: Path,
    samples: list[MapSample],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    total = _enumerate_faults(site, when, error, False, tmp_path, samples, monkeypatch)
    # Two flushes and the final save: every site is called at least once per flush.
    assert total >= 2


@pytest.mark.parametrize("site", ["fsync", "replace", "os.write", "parquet.write_table"])
def test_a_persistent_disk_full_from_any_call_on_is_survived(
    site: str, tmp_path: Path, samples: list[MapSample], monkeypatch: pytest.MonkeyPatch
) -> None:
    """ENOSPC from the n-th call on: close's retry fails too, the cache stays sound."""
    assert _enumerate_faults(site, "before", "ENOSPC", True, tmp_path, samples, monkeypatch) >= 2


@pytest.mark.parametrize("when", ["before", "after"])
def test_faults_at_the_rename_of_file_systems_without_hard_links(
    when: str, tmp_path: Path, samples: list[MapSample], monkeypatch: pytest.MonkeyPatch
) -> None:
    _no_hard_links(monkeypatch)
    total = _enumerate_faults(
        "rename", when, "KeyboardInterrupt", False, tmp_path, samples, monkeypatch
    )
    assert total == 2  # one rename per shard


def test_issue_repro_interrupt_in_the_manifest_save_duplicates_no_shard(
    tmp_path: Path, samples: list[MapSample], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 14's repro: `manifest.fsync_dir` raises KeyboardInterrupt on its 3rd call; 20
    samples in shards of 10. Today's main lists the first 10 samples twice."""
    calls = 0
    original = mapdata.cache.manifest.fsync_dir

    def interrupting(directory: str | Path) -> None:
        nonlocal calls
        calls += 1
        if calls == 3:
            raise KeyboardInterrupt
        original(directory)

    monkeypatch.setattr(mapdata.cache.manifest, "fsync_dir", interrupting)
    out = tmp_path / "c"
    with (
        pytest.raises(KeyboardInterrupt),
        CacheWriter(out, CONFIG, "synthetic", "val", shard_size=SHARD_SIZE) as writer,
    ):
        for sample in samples:
            writer.add(sample)
    monkeypatch.setattr(mapdata.cache.manifest, "fsync_dir", original)
    listed = _listed_ids(out)  # today: InputError "sample_id occurs twice"
    assert len(listed) == len(set(listed)) and listed
    _assert_sound_and_rerun_completes(out, samples, "issue repro")
