"""The Ray executor on a local Ray (127.0.0.1, 2 CPUs): same samples as a local run, a killed
worker retried without loss or duplicates, resume after a killed driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

# Ray binds to the machine's routable address unless told it is a single-node, loopback-only
# instance; this switch (read when ray is imported) keeps every Ray socket on 127.0.0.1.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'mapdata[ray]')")

from mapdata.cache.manifest import MANIFEST_NAME, shard_file_name  # noqa: E402
from mapdata.cache.reader import MapCache  # noqa: E402
from mapdata.cache.verify import verify_cache  # noqa: E402
from mapdata.cache.writer import CacheWriter  # noqa: E402
from mapdata.run import ConversionSummary, RunOptions, run_conversion  # noqa: E402
from mapdata.run import ray as ray_executor  # noqa: E402
from mapdata.run.ray import SHARDS_PER_TASK  # noqa: E402
from mapdata.types import GTConfig, MapSample  # noqa: E402
from tests.conftest import REPO_ROOT  # noqa: E402
from tests.fakes import CONFIG, FakeConverter, FakeTask, expected_samples  # noqa: E402

pytestmark = [pytest.mark.ray, pytest.mark.slow]

# Ray workers import tests.fakes to unpickle the fake converter.
WORKER_PATH = str(REPO_ROOT)


@pytest.fixture(scope="module")
def ray_address() -> Iterator[str]:
    # Workers inherit the environment Ray's node processes start with (a runtime_env would
    # route every worker start through Ray's runtime-env agent, which is slower).
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = WORKER_PATH
    try:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    finally:
        if saved is None:
            del os.environ["PYTHONPATH"]
        else:
            os.environ["PYTHONPATH"] = saved
    address = ray.get_runtime_context().gcs_address
    assert address.startswith("127.0.0.1:"), address
    yield address
    ray.shutdown()


def convert_into(out: Path, tasks: list[FakeTask], executor: str) -> ConversionSummary:
    with CacheWriter(out, CONFIG, "fake", "val", shard_size=4) as writer:
        return run_conversion(tasks, FakeConverter(), writer, RunOptions(executor=executor))


def assert_same_samples(cache_dir: Path, expected: list[MapSample]) -> None:
    """Row by row, every column, in (scene_id, timestamp_ns) order; each sample exactly once."""
    rows = list(MapCache(cache_dir, with_mask=True))
    rows.sort(key=lambda s: (s.scene_id, s.timestamp_ns))
    assert [s.sample_id for s in rows] == [s.sample_id for s in expected]
    for got, want in zip(rows, expected, strict=True):
        assert (got.dataset, got.split, got.scene_id, got.location, got.timestamp_ns) == (
            want.dataset,
            want.split,
            want.scene_id,
            want.location,
            want.timestamp_ns,
        )
        for name in ("ego2global", "lidar2ego", "instance_class", "instance_closed"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert np.array_equal(got.instance_points, want.instance_points)
        assert np.array_equal(got.mask, want.mask)
        assert len(got.instance_polyline) == len(want.instance_polyline)
        for a, b in zip(got.instance_polyline, want.instance_polyline, strict=True):
            assert np.array_equal(a, b)
    report = verify_cache(cache_dir)
    assert report.ok, report.problems


def manifest_of(cache_dir: Path) -> dict:
    return json.loads((cache_dir / MANIFEST_NAME).read_text())


def test_ray_and_local_runs_write_the_same_samples(
    tmp_path: Path, ray_address: str, capsys: pytest.CaptureFixture[str]
) -> None:
    tasks = [FakeTask("d", 5), FakeTask("a", 9), FakeTask("c", 4, fail="input"), FakeTask("b", 6)]
    local = convert_into(tmp_path / "local", tasks, "local")
    on_ray = convert_into(tmp_path / "ray", tasks, "ray")
    captured = capsys.readouterr()
    # Both executors report failures on stderr, never on stdout (the summary line's place).
    assert captured.err.count("FAILED c: /data/c/map.json [c]: malformed JSON") == 2
    assert "FAILED" not in captured.out
    for summary in (local, on_ray):
        assert (summary.written, dict(summary.discarded)) == (17, {"missing_camera": 3})
        assert [f.scene_id for f in summary.failures] == ["c"] and summary.exit_code == 2
        assert "/data/c/map.json [c]: malformed JSON" in summary.failures[0].message
    expected = expected_samples(tasks)
    assert_same_samples(tmp_path / "local", expected)
    assert_same_samples(tmp_path / "ray", expected)
    # Row order is the same too: the driver lists task (scene) shards in scene order.
    assert MapCache(tmp_path / "ray").sample_ids == MapCache(tmp_path / "local").sample_ids
    local_manifest, ray_manifest = manifest_of(tmp_path / "local"), manifest_of(tmp_path / "ray")
    for key in ("num_samples", "config_hash", "discarded", "discarded_samples"):
        assert ray_manifest[key] == local_manifest[key], key
    # Shard boundaries differ: every Ray task writes its own shards (a = 8 samples -> 4 + 4).
    assert [s["num_rows"] for s in local_manifest["shards"]] == [4, 4, 4, 4, 1]
    assert [s["num_rows"] for s in ray_manifest["shards"]] == [4, 4, 4, 1, 4]
    # The failed task's block (index 2) stays empty; no stray files are left.
    assert [s["file"] for s in ray_manifest["shards"]] == [
        shard_file_name(i) for i in (0, 1, 1000, 1001, 3000)
    ]
    assert sorted(p.name for p in (tmp_path / "ray").glob("*part-*")) == sorted(
        s["file"] for s in ray_manifest["shards"]
    )


def test_a_worker_killed_after_writing_a_shard_is_retried_without_loss_or_duplicates(
    tmp_path: Path, ray_address: str
) -> None:
    out = tmp_path / "cache"
    out.mkdir()
    marker = out.parent / "killed-once"
    first_shard_of_k = shard_file_name(1 * SHARDS_PER_TASK)
    killer = FakeTask("k", 12, kill_marker=str(out / marker.name), watch=first_shard_of_k)
    tasks = [FakeTask("a", 6), killer]
    summary = convert_into(out, tasks, "ray")
    assert (out / marker.name).read_text() == "killed"
    assert summary.exit_code == 0 and summary.written == 5 + 11
    assert_same_samples(out, expected_samples(tasks))
    listed = [s["file"] for s in manifest_of(out)["shards"]]
    # The dead attempt's shard is not part of the cache and was deleted once no task ran;
    # the retry wrote under fresh names of its block.
    assert first_shard_of_k not in listed and not (out / first_shard_of_k).exists()
    assert all(int(name[5:-8]) > SHARDS_PER_TASK for name in listed[2:])


def test_a_task_whose_worker_always_dies_is_a_reported_failure(
    tmp_path: Path, ray_address: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Retries themselves are shown above; without them the lost task is reported sooner.
    monkeypatch.setattr(ray_executor, "MAX_RETRIES", 0)
    tasks = [FakeTask("a", 3), FakeTask("b", 3, fail="die"), FakeTask("c", 3)]
    summary = convert_into(tmp_path, tasks, "ray")
    assert [f.scene_id for f in summary.failures] == ["b"] and summary.exit_code == 1
    assert not summary.failures[0].bad_input
    assert_same_samples(tmp_path, expected_samples([tasks[0], tasks[2]]))


def test_a_task_writing_ids_another_task_wrote_is_refused(tmp_path: Path, ray_address: str) -> None:
    tasks = [FakeTask("a", 3), FakeTask("b", 3, id_prefix="a")]
    summary = convert_into(tmp_path, tasks, "ray")
    assert [f.scene_id for f in summary.failures] == ["b"] and summary.exit_code == 2
    assert "[a/000]: sample already written" in summary.failures[0].message
    assert MapCache(tmp_path).sample_ids == ["a/000", "a/002"]
    assert verify_cache(tmp_path).ok  # b's shard was never listed, and is gone


@pytest.mark.fixtures
def test_the_av2_converter_on_ray_writes_what_it_writes_locally(
    tmp_path: Path, ray_address: str, av2_sensor_val: Path
) -> None:
    av2 = pytest.importorskip("mapdata.converters.av2", reason="the AV2 converter is not here")
    config = GTConfig()
    converter = av2.Av2Converter(av2_sensor_val.parent, "val", config, frames="poses", hz=1.0)
    logs = converter.list_tasks().tasks[:2]
    summaries = {}
    for executor in ("local", "ray"):
        with CacheWriter(tmp_path / executor, config, converter.name, "val") as writer:
            options = RunOptions(executor=executor)
            summaries[executor] = run_conversion(logs, converter, writer, options)
    assert summaries["ray"].exit_code == summaries["local"].exit_code == 0
    assert summaries["ray"].written == summaries["local"].written > 0
    assert_same_samples(tmp_path / "ray", list(MapCache(tmp_path / "local", with_mask=True)))


def test_worker_init_runs_once_in_each_worker_process(tmp_path: Path, ray_address: str) -> None:
    tasks = [FakeTask(name, 3) for name in "abcdef"]
    converter = FakeConverter(str(tmp_path / "inits.txt"))
    with CacheWriter(tmp_path / "cache", CONFIG, "fake", "val", shard_size=4) as writer:
        summary = run_conversion(tasks, converter, writer, RunOptions(executor="ray"))
    assert summary.exit_code == 0 and summary.written == 12
    pids = (tmp_path / "inits.txt").read_text().split()
    # Once per process (never twice in one), not once per task: 2 CPUs reuse their workers.
    assert len(set(pids)) == len(pids) and 1 <= len(pids) < len(tasks)


DRIVER = """
import sys
import ray
from mapdata.cache.writer import CacheWriter
from mapdata.run import RunOptions, run_conversion
from tests.fakes import CONFIG, FakeConverter, FakeTask

out, gate, address = sys.argv[1:]
ray.init(address=address)
tasks = [FakeTask("a", 4), FakeTask("b", 5), FakeTask("z", 4, gate=gate)]
with CacheWriter(out, CONFIG, "fake", "val", shard_size=4) as writer:
    run_conversion(tasks, FakeConverter(), writer, RunOptions(executor="ray"))
"""


def test_resume_after_a_killed_driver(tmp_path: Path, ray_address: str) -> None:
    out, gate = tmp_path / "cache", tmp_path / "never-opened"
    env = {**os.environ, "PYTHONPATH": WORKER_PATH}
    driver = subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(out), str(gate), ray_address],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 120
    try:
        # a and b are listed; z is still running (waiting on its gate) when the driver dies.
        while not (out / MANIFEST_NAME).exists() or manifest_of(out)["num_samples"] < 3 + 4:
            assert driver.poll() is None, driver.stderr.read().decode() if driver.stderr else ""
            assert time.monotonic() < deadline, "driver made no progress"
            time.sleep(0.2)
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    assert manifest_of(out)["discarded"] == {"missing_camera": 2}
    tasks = [FakeTask("a", 4), FakeTask("b", 5), FakeTask("z", 4)]
    summary = convert_into(out, tasks, "ray")
    assert summary.already_cached == 7 and summary.written == 3
    assert dict(summary.discarded) == {"missing_camera": 3}  # a and b discard again
    assert manifest_of(out)["discarded"] == {"missing_camera": 3}  # counted once per sample
    assert_same_samples(out, expected_samples(tasks))


def test_limit_writes_exactly_as_many_samples_as_a_local_run(
    tmp_path: Path, ray_address: str
) -> None:
    tasks = [FakeTask("a", 5), FakeTask("b", 5), FakeTask("c", 5)]
    summaries = {}
    for executor in ("local", "ray"):
        with CacheWriter(tmp_path / executor, CONFIG, "fake", "val", shard_size=4) as writer:
            options = RunOptions(executor=executor, limit=6)
            summaries[executor] = run_conversion(tasks, FakeConverter(), writer, options)
    assert summaries["ray"].written == summaries["local"].written == 6
    assert summaries["ray"].discarded == summaries["local"].discarded
    ids = MapCache(tmp_path / "ray").sample_ids
    assert (
        ids
        == MapCache(tmp_path / "local").sample_ids
        == ["a/000", "a/002", "a/003", "a/004", "b/000", "b/002"]
    )
    # b's first, unlimited attempt was superseded: its shard is gone.
    listed = [s["file"] for s in manifest_of(tmp_path / "ray")["shards"]]
    assert sorted(p.name for p in (tmp_path / "ray").glob("*part-*")) == sorted(listed)
