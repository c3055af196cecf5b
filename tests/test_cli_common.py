"""Shared converter options: ROI parsing, the GTConfig they build, and their validation
(bad arguments exit 2 with a message, before any work)."""

from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mapdata.cli.common import (
    add_conversion_options,
    config_from_args,
    parse_roi,
    validate_conversion_args,
)
from mapdata.types import MAX_THICKNESS, GTConfig
from tests.conftest import REPO_ROOT


def test_parse_roi_forms() -> None:
    assert parse_roi("60x30") == (-30.0, -15.0, 30.0, 15.0)
    assert parse_roi("-10,-5,50,5") == (-10.0, -5.0, 50.0, 5.0)
    for bad in ("60", "1,2,3", "axb"):
        with pytest.raises(argparse.ArgumentTypeError, match="--roi"):
            parse_roi(bad)


def test_config_from_args_uses_defaults_and_overrides() -> None:
    parser = argparse.ArgumentParser()
    add_conversion_options(parser, default_origin="lidar")
    config = config_from_args(parser.parse_args(["--roi", "90x45", "--num-points", "30"]))
    assert config.origin == "lidar" and config.num_points == 30
    assert config.raster_shape == (3, 300, 150)
    with pytest.raises(ValueError, match="resolution"):
        config_from_args(parser.parse_args(["--resolution", "0.7"]))


def shared_args(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, required=True)
    add_conversion_options(parser, default_origin="ego")
    return parser.parse_args(list(extra))


def read_only_dir(tmp_path: Path) -> Path:
    """A directory this process cannot create files in: a mode-0555 folder, or (as root, who
    ignores modes) a folder of the read-only /proc file system."""
    if os.geteuid() != 0:
        folder = tmp_path / "locked"
        folder.mkdir(mode=0o555)
        return folder
    return Path("/proc/self")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (["--limit", "0"], "--limit must be >= 1, got 0"),
        (["--shard-size", "0"], "--shard-size must be >= 1, got 0"),
        (["--shard-size", "-5"], "--shard-size must be >= 1, got -5"),
        (["--thickness", "1000"], f"--thickness must be 1..{MAX_THICKNESS} px, got 1000"),
        (["--thickness", "0"], f"--thickness must be 1..{MAX_THICKNESS} px, got 0"),
    ],
)
def test_bad_run_options_are_named(tmp_path: Path, extra: list[str], message: str) -> None:
    assert validate_conversion_args(shared_args("--out", str(tmp_path / "c"), *extra)) == message


def test_out_must_be_a_writable_directory(tmp_path: Path) -> None:
    a_file = tmp_path / "file.txt"
    a_file.write_text("not a cache")
    problem = validate_conversion_args(shared_args("--out", str(a_file)))
    assert problem == f"--out {a_file} is a file, not a directory"
    below_a_file = validate_conversion_args(shared_args("--out", str(a_file / "cache")))
    assert below_a_file is not None and "is a file, not a directory" in below_a_file
    locked = read_only_dir(tmp_path)
    problem = validate_conversion_args(shared_args("--out", str(locked / "cache")))
    assert problem is not None and problem.startswith(f"--out {locked / 'cache'}: cannot write")
    assert validate_conversion_args(shared_args("--out", str(tmp_path / "new" / "cache"))) is None
    assert not (tmp_path / "new").exists()  # checking creates nothing


def test_the_thickness_bound_is_a_config_error_too() -> None:
    with pytest.raises(ValueError, match=f"thickness must be 1..{MAX_THICKNESS} px"):
        GTConfig(thickness=MAX_THICKNESS + 1)
    assert GTConfig(thickness=MAX_THICKNESS).thickness == MAX_THICKNESS


@pytest.mark.parametrize("cli", ["prepare_av2", "prepare_nuscenes"])
@pytest.mark.parametrize(
    ("extra", "text"),
    [
        (["--shard-size", "0"], "--shard-size must be >= 1"),
        (["--thickness", "1000"], "--thickness must be 1..50 px"),
        (["--workers", "0"], "--workers must be >= 1"),
        (["--limit", "-1"], "--limit must be >= 1"),
    ],
)
def test_the_converter_clis_exit_2_naming_the_option(
    tmp_path: Path, cli: str, extra: list[str], text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    main = importlib.import_module(f"mapdata.cli.{cli}").main
    argv = ["--root", str(tmp_path / "no-data"), "--split", "mini_train"]
    argv += ["--version", "v1.0-mini"] if cli == "prepare_nuscenes" else []
    argv += ["--out", str(tmp_path / "cache"), *extra]
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's parser.error
        code = exit_.code
    assert code == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()


def test_an_out_that_is_a_file_exits_2_without_a_traceback(tmp_path: Path) -> None:
    a_file = tmp_path / "cache"
    a_file.write_text("x")
    args = ["--root", str(tmp_path), "--split", "val", "--out", str(a_file), "--workers", "1"]
    done = subprocess.run(
        [sys.executable, "-m", "mapdata.cli.prepare_av2", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        timeout=120,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert f"--out {a_file} is a file, not a directory" in done.stderr
    assert "Traceback" not in done.stderr
