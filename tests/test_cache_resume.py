"""Resume after SIGKILL, the config guard, discards across reruns, the directory lock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.synthetic import synthetic_samples
from mapdata.cache.verify import verify_cache
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.types import Discard, GTConfig

NUM_SAMPLES = 60

# A converter-like writer: every 7th frame is discarded, the others written in shards of 5.
WRITER_SCRIPT = """
import sys, time
from mapdata.cache.synthetic import synthetic_samples
from mapdata.cache.writer import CacheWriter
from mapdata.types import Discard, GTConfig

out, delay, NUM_SAMPLES = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
config = GTConfig()
samples = synthetic_samples(NUM_SAMPLES, config, samples_per_scene=12, counts=(2, 1, 1))
with CacheWriter(out, config, "synthetic", "val", shard_size=5, row_group_size=2) as writer:
    done = writer.done_ids
    for index, sample in enumerate(samples):
        if sample.sample_id in done:
            continue
        if index % 7 == 3:
            writer.discard(Discard(sample.sample_id, "missing_camera"))
        else:
            writer.add(sample)
        time.sleep(delay)
summary = writer.close()
print(f"written={summary.written} discarded={sum(summary.discarded.values())}")
"""


def _run_writer(out: Path, delay: float, repo_root: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(out), str(delay), str(NUM_SAMPLES)],
        env={**os.environ, "PYTHONPATH": str(repo_root)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _listed_shards(out: Path) -> int:
    try:
        return len(json.loads((out / "manifest.json").read_text())["shards"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


@pytest.mark.slow
def test_sigkill_mid_run_then_rerun_gives_every_sample_exactly_once(
    tmp_path: Path, repo_root: Path
) -> None:
    out = tmp_path / "cache"
    writer = _run_writer(out, delay=0.02, repo_root=repo_root)
    deadline = time.monotonic() + 60
    while _listed_shards(out) < 3 and time.monotonic() < deadline and writer.poll() is None:
        time.sleep(0.01)
    assert writer.poll() is None, "writer finished before it could be killed"
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    assert writer.returncode == -signal.SIGKILL
    partial = MapCache(out)
    assert 0 < len(partial) < NUM_SAMPLES

    rerun = _run_writer(out, delay=0.0, repo_root=repo_root)
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    expected = [
        s.sample_id
        for i, s in enumerate(synthetic_samples(NUM_SAMPLES, GTConfig(), samples_per_scene=12))
        if i % 7 != 3
    ]
    cache = MapCache(out)
    assert sorted(cache.sample_ids) == sorted(expected)
    assert len(set(cache.sample_ids)) == len(cache.sample_ids)
    manifest = cache.manifest
    assert manifest["discarded"] == {"missing_camera": 9}
    assert manifest["num_samples"] == len(expected)
    assert f"written={len(expected) - len(partial)}" in stdout
    report = verify_cache(out)
    assert report.ok, report.problems


def test_resume_skips_done_ids_and_keeps_discards_once(tmp_path: Path) -> None:
    config = GTConfig()
    samples = synthetic_samples(12, config, samples_per_scene=6, counts=(1, 1, 1))
    out = tmp_path / "c"
    with CacheWriter(out, config, "synthetic", "val", shard_size=4) as writer:
        for sample in samples[:9]:
            writer.add(sample)
        writer.discard(Discard("scene-00001/x", "no_pose"))
    with CacheWriter(out, config, "synthetic", "val", shard_size=4) as writer:
        assert writer.done_ids == frozenset(s.sample_id for s in samples[:9])
        assert writer.done_ids_for_scene("scene-00001") == frozenset(
            s.sample_id for s in samples[6:9]
        )
        for sample in samples:
            writer.add(sample)
        writer.discard(Discard("scene-00001/x", "no_pose"))
    summary = writer.close()
    assert (summary.written, summary.skipped) == (3, 9)
    assert summary.total_samples == 12 and summary.total_discarded == {"no_pose": 1}
    assert MapCache(out).sample_ids == [s.sample_id for s in samples]


def test_orphan_shard_from_a_kill_after_rename_is_removed(tmp_path: Path) -> None:
    config = GTConfig()
    samples = synthetic_samples(4, config, counts=(1, 0, 0))
    out = tmp_path / "c"
    with CacheWriter(out, config, "synthetic", "val", shard_size=2) as writer:
        for sample in samples:
            writer.add(sample)
    # Simulate a kill between the rename of part-00002 and the manifest update.
    (out / "part-00002.parquet").write_bytes((out / "part-00001.parquet").read_bytes())
    (out / ".part-00003.parquet.123.tmp").write_bytes(b"half a shard")
    assert not verify_cache(out).ok
    with CacheWriter(out, config, "synthetic", "val", shard_size=2) as writer:
        pass
    summary = writer.close()
    assert summary.removed_files == [".part-00003.parquet.123.tmp", "part-00002.parquet"]
    assert verify_cache(out).ok
    assert len(MapCache(out)) == 4


def test_other_config_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "c"
    samples = synthetic_samples(3, GTConfig(), counts=(1, 1, 0))
    with CacheWriter(out, GTConfig(), "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    other = GTConfig(thickness=5)
    with pytest.raises(InputError, match=r"manifest\.json.*another config.*thickness: 3 -> 5"):
        CacheWriter(out, other, "synthetic", "val")
    with pytest.raises(InputError, match=r"synthetic/val.*synthetic/train"):
        CacheWriter(out, GTConfig(), "synthetic", "train")
    with CacheWriter(out, other, "synthetic", "val", overwrite=True) as writer:
        assert writer.done_ids == frozenset()
    cache = MapCache(out)
    assert len(cache) == 0 and cache.config == other
    assert sorted(p.name for p in out.iterdir()) == [".lock", "manifest.json"]


def test_second_writer_on_the_same_directory_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "c"
    with (
        CacheWriter(out, GTConfig(), "synthetic", "val"),
        pytest.raises(InputError, match="another writer"),
    ):
        CacheWriter(out, GTConfig(), "synthetic", "val")
    CacheWriter(out, GTConfig(), "synthetic", "val").close()


def test_writer_rejects_bad_samples_naming_the_sample(tmp_path: Path) -> None:
    config = GTConfig()
    sample = synthetic_samples(1, config, counts=(1, 0, 0))[0]
    with CacheWriter(tmp_path / "c", config, "synthetic", "val") as writer:
        bad = synthetic_samples(1, config, counts=(1, 0, 0))[0]
        bad.instance_polyline = [bad.instance_polyline[0].astype("float64")]
        with pytest.raises(InputError, match=r"scene-00000/\d+.*instance_polyline\[0\].*float32"):
            writer.add(bad)
        writer.add(sample)
        with pytest.raises(InputError, match="added twice"):
            writer.add(sample)
        with pytest.raises(InputError, match="both written and discarded"):
            writer.discard(Discard(sample.sample_id, "late"))


def test_manifest_records_library_versions(tmp_path: Path) -> None:
    with CacheWriter(tmp_path / "c", GTConfig(), "av2", "val", versions={"av2": "0.3.6"}):
        pass
    versions = MapCache(tmp_path / "c").manifest["versions"]
    assert versions["av2"] == "0.3.6" and versions["numpy"] == np.__version__
    assert {"shapely", "pyarrow", "opencv"} <= set(versions)
