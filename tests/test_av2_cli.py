"""`prepare_av2` end to end on synthetic logs: cache contents, failures, resume, exit codes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.prepare_av2 import main
from mapdata.converters.av2 import Av2Converter
from mapdata.converters.av2.logs import FAILED_LOGS
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.types import GTConfig, MapSample
from tests.conftest import REPO_ROOT


def prepare(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mapdata.cli.prepare_av2", *map(str, args)],
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    root = tmp_path / "av2"
    split = root / "val"
    write_av2_log(split, SyntheticAv2Log("log-good", seed=1, num_sweeps=5))
    missing = {"ring_front_center": [2]}
    write_av2_log(split, SyntheticAv2Log("log-gaps", seed=2, num_sweeps=4, missing_images=missing))
    write_av2_log(split, SyntheticAv2Log(FAILED_LOGS[1], seed=3, num_sweeps=2))
    broken = write_av2_log(split, SyntheticAv2Log("log-broken", seed=4, num_sweeps=2))
    archive = next((broken / "map").glob("log_map_archive_*.json"))
    archive.write_text(archive.read_text()[:100])
    return root


@pytest.mark.slow  # starts the CLI twice as a subprocess (~4 s per start)
def test_a_bad_log_fails_alone_and_the_rest_is_cached(dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "cache"
    result = prepare("--root", dataset, "--split", "val", "--out", out, "--workers", "1")
    assert result.returncode == 2, result.stderr
    report = result.stdout + result.stderr  # the runner reports failures with tqdm.write
    assert "FAILED log-broken" in report and "malformed JSON" in report
    summary = result.stdout.strip().splitlines()[-1]
    assert "wrote 8 samples" in summary and "missing_camera: 1" in summary
    assert "failed 1/3 tasks" in summary and "excluded 1 failed-list logs" in summary
    cache = MapCache(out, with_mask=True)
    ids = [cache[i].sample_id for i in range(len(cache))]
    assert sorted({i.split("/")[0] for i in ids}) == ["log-gaps", "log-good"]
    # What the cache holds is exactly what the converter builds.
    converter = Av2Converter(dataset, "val", GTConfig())
    (task,) = [t for t in converter.list_tasks().tasks if t.scene_id == "log-good"]
    expected = [s for s in converter.convert_task(task, frozenset()) if isinstance(s, MapSample)]
    for sample in expected:
        cached = cache.get(sample.sample_id)
        assert np.array_equal(cached.instance_points, sample.instance_points)
        assert np.array_equal(cached.mask, sample.mask)
        assert [c.path for c in cached.cameras] == [c.path for c in sample.cameras]

    again = prepare("--root", dataset / "val", "--split", "val", "--out", out, "--workers", "1")
    assert "wrote 0 samples (8 already cached)" in again.stdout


def run_main(*args: str | Path) -> int:
    """The CLI's main() in this process: same code path as the console script, no start-up."""
    return main([str(a) for a in args])


def test_another_config_needs_overwrite(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cache"
    base = ("--root", dataset, "--split", "val", "--out", out, "--workers", "1")
    broken = dataset / "val" / "log-broken"
    for path in sorted(broken.rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()
    broken.rmdir()
    assert run_main(*base) == 0
    assert run_main(*base, "--num-points", "10") == 2
    assert "config" in capsys.readouterr().err.lower()
    assert run_main(*base, "--num-points", "10", "--overwrite") == 0
    assert MapCache(out)[0].instance_points.shape[1] == 10


def test_bad_arguments_exit_2(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cache"
    assert run_main("--root", dataset, "--split", "val", "--out", out, "--origin", "lidar") == 2
    assert "ego frame" in capsys.readouterr().err
    assert run_main("--root", tmp_path / "missing", "--split", "val", "--out", out) == 2
    assert "missing" in capsys.readouterr().err
    assert run_main("--root", dataset, "--split", "val", "--out", out, "--resolution", "0.7") == 2
    assert "resolution" in capsys.readouterr().err
    assert not out.exists()  # nothing written on bad arguments


def test_bad_hz_and_mismatched_split_exit_2(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cache"
    poses = ("--frames", "poses", "--workers", "1")
    assert run_main("--root", dataset, "--split", "val", "--out", out, *poses, "--hz", "inf") == 2
    assert "--hz" in capsys.readouterr().err
    assert run_main("--root", dataset / "val", "--split", "train", "--out", out, *poses) == 2
    assert "not 'train'" in capsys.readouterr().err
    assert not out.exists()


def test_an_empty_log_folder_is_reported_by_name(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (dataset / "val" / "log-empty").mkdir()
    out = tmp_path / "cache"
    run_main("--root", dataset, "--split", "val", "--out", out, "--workers", "1")
    assert "skipped 1 folders that hold no log (log-empty)" in capsys.readouterr().out


def test_a_rerun_with_other_frame_options_is_refused(tmp_path: Path, capsys) -> None:
    """--hz and --frames decide which samples exist: a resume under others must not mix sets."""
    root = tmp_path / "av2"
    write_av2_log(root / "val", SyntheticAv2Log("log-a", seed=1, num_sweeps=8))
    out = tmp_path / "cache"
    base = ["--root", str(root), "--split", "val", "--out", str(out), "--workers", "1"]
    poses = [*base, "--frames", "poses"]
    assert main([*poses, "--hz", "10"]) == 0
    rows = len(MapCache(out))
    capsys.readouterr()
    assert main([*poses, "--hz", "3"]) == 2
    message = capsys.readouterr().err
    assert "--hz: 10.0 -> 3.0" in message and "--overwrite" in message
    assert main(base) == 2  # --frames sensor
    assert "--frames: 'poses' -> 'sensor'" in capsys.readouterr().err
    assert len(MapCache(out)) == rows
    assert main([*poses, "--hz", "3", "--overwrite"]) == 0
    assert 0 < len(MapCache(out)) < rows
