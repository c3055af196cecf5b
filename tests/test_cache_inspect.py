"""`mapdata inspect DIR [--verify]`: summary, integrity verdict and exit codes."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.cli.inspect_cmd import inspect_main
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import ALL_CLASS_NAMES, Discard, GTConfig


@pytest.fixture
def cache_dir(tmp_path: Path) -> Path:
    out = tmp_path / "c"
    with CacheWriter(out, GTConfig(), "synthetic", "val", shard_size=3) as writer:
        for sample in synthetic_samples(7, GTConfig(), counts=(1, 1, 1)):
            writer.add(sample)
        writer.discard(Discard("x/1", "no_pose"))
    return out


def test_summary_and_verify_ok(cache_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert inspect_main([str(cache_dir), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "dataset/split: synthetic/val" in out
    assert "samples: 7 in 3 shards" in out
    assert "discarded: no_pose=1" in out
    assert "verify: OK: 3 shards, 7 rows" in out


def test_verify_reports_a_changed_byte(cache_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    shard = cache_dir / "part-00002.parquet"
    data = bytearray(shard.read_bytes())
    data[len(data) // 3] ^= 0x01
    shard.write_bytes(bytes(data))
    assert inspect_main([str(cache_dir)]) == 0  # without --verify: manifest only
    assert inspect_main([str(cache_dir), "--verify"]) == 1
    captured = capsys.readouterr()
    assert f"problem: {shard}: sha256" in captured.err
    assert "verify: FAILED" in captured.out


def test_verify_counts_rows_against_the_manifest(
    cache_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # A shard swapped for another valid shard: checksum and row count both disagree.
    other = tmp_path / "other"
    with CacheWriter(other, GTConfig(), "synthetic", "val", shard_size=5) as writer:
        for sample in synthetic_samples(5, GTConfig(), seed=9, counts=(1, 0, 0)):
            writer.add(sample)
    (cache_dir / "part-00000.parquet").write_bytes((other / "part-00000.parquet").read_bytes())
    assert inspect_main([str(cache_dir), "--verify"]) == 1
    assert "5 rows, the manifest says 3" in capsys.readouterr().err


def test_cli_exit_codes_as_a_subprocess(cache_dir: Path, tmp_path: Path, repo_root: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(repo_root)}
    command = [sys.executable, "-m", "mapdata.cli.inspect_cmd"]
    done = subprocess.run([*command, str(cache_dir), "--verify"], env=env, capture_output=True)
    assert done.returncode == 0, done.stderr
    missing = subprocess.run([*command, str(tmp_path / "nope")], env=env, capture_output=True)
    assert missing.returncode == 2
    assert b"no manifest.json" in missing.stderr
    bad_args = subprocess.run([*command], env=env, capture_output=True)
    assert bad_args.returncode == 2


def test_summary_counts_instances_per_class_of_the_config(
    cache_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Per-class counts: the config's classes, centerline included in a four-class cache."""
    assert inspect_main([str(cache_dir)]) == 0
    assert "instances: 21 (7 divider, 7 ped_crossing, 7 boundary)\n" in capsys.readouterr().out
    four = GTConfig(classes=ALL_CLASS_NAMES)
    out = tmp_path / "four"
    with CacheWriter(out, four, "synthetic", "val", shard_size=2) as writer:
        for sample in synthetic_samples(5, four, counts=(2, 1, 0, 3)):
            writer.add(sample)
    assert inspect_main([str(out)]) == 0
    summary = capsys.readouterr().out
    assert "instances: 30 (10 divider, 5 ped_crossing, 0 boundary, 15 centerline)\n" in summary


def test_summary_says_how_many_samples_record_track_ids(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = GTConfig(roi=(-20.0, -10.0, 20.0, 10.0), num_points=5, resolution=1.0)
    samples = synthetic_samples(3, config)
    with CacheWriter(tmp_path / "c", config, "synthetic", "val") as writer:
        writer.add(replace(samples[0], instance_track_id=np.arange(samples[0].num_instances)))
        for sample in samples[1:]:
            writer.add(sample)
    assert inspect_main([str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "track ids: recorded for 1 of 3 samples" in out and "--overwrite" in out
