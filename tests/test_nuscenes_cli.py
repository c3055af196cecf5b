"""prepare_nuscenes end to end: synthetic dataset -> real devkit -> Parquet cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.prepare_nuscenes import main
from mapdata.synthetic.nuscenes import write_nuscenes
from tests.conftest import REPO_ROOT


@pytest.fixture(scope="module")
def dataroot(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nus")
    write_nuscenes(root, num_scenes=4, samples_per_scene=5, seed=9, mask_resolution=None)
    return root


def _args(root: Path, out: Path, *extra: str) -> list[str]:
    return [
        "--root",
        str(root),
        "--version",
        "v1.0-mini",
        "--split",
        "mini_train",
        "--out",
        str(out),
        "--workers",
        "1",
        *extra,
    ]


def test_converts_resumes_and_refuses_another_config(dataroot: Path, tmp_path: Path, capsys):
    out = tmp_path / "cache"
    assert main(_args(dataroot, out)) == 0
    assert "wrote 10 samples" in capsys.readouterr().out
    cache = MapCache(out, with_mask=True)
    assert len(cache) == 10 and cache.config.origin == "lidar"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["dataset"] == "nuscenes" and manifest["split"] == "mini_train"
    rows = [(s.scene_id, s.timestamp_ns) for s in cache]
    assert rows == sorted(rows)
    sample = cache[0]
    assert len(sample.cameras) == 6 and sample.mask.shape == (3, 200, 100)
    assert sample.num_instances > 0
    # Rerun: nothing new, everything already cached.
    assert main(_args(dataroot, out)) == 0
    assert "wrote 0 samples (10 already cached)" in capsys.readouterr().out
    # Another config into the same cache is bad input unless --overwrite.
    assert main(_args(dataroot, out, "--origin", "ego")) == 2
    assert "manifest.json" in capsys.readouterr().err
    assert main(_args(dataroot, out, "--origin", "ego", "--overwrite", "--limit", "3")) == 0
    assert len(MapCache(out)) == 3 and MapCache(out).config.origin == "ego"


def test_same_input_same_shards(dataroot: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert main(_args(dataroot, tmp_path / name, "--num-points", "10")) == 0
    shard_a = (tmp_path / "a" / "part-00000.parquet").read_bytes()
    assert shard_a == (tmp_path / "b" / "part-00000.parquet").read_bytes()
    points = MapCache(tmp_path / "a")[0].instance_points
    assert points.shape[1:] == (10, 3) and np.isfinite(points).all()


def test_bad_arguments_and_input_exit_2(dataroot: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cache"
    assert main(_args(dataroot, out, "--resolution", "0.7")) == 2
    assert "resolution" in capsys.readouterr().err
    bad_version = _args(dataroot, out)
    bad_version[3] = "v1.0-trainval"
    assert main(bad_version) == 2
    assert "no nuScenes version folder 'v1.0-trainval'" in capsys.readouterr().err
    incompatible = _args(dataroot, out)
    incompatible[5] = "val"
    assert main(incompatible) == 2
    assert "needs a *-trainval version" in capsys.readouterr().err


@pytest.mark.slow
def test_module_entry_point_with_two_workers_and_a_missing_map(tmp_path: Path) -> None:
    root = tmp_path / "nus"
    write_nuscenes(root, num_scenes=4, samples_per_scene=3, seed=4, mask_resolution=None)
    (root / "maps" / "expansion" / "boston-seaport.json").unlink()
    args = _args(root, tmp_path / "cache")
    args[args.index("--workers") + 1] = "2"
    done = subprocess.run(
        [sys.executable, "-m", "mapdata.cli.prepare_nuscenes", *args],
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    # mini_train holds scene-0061 (singapore-onenorth) and scene-0553 (boston-seaport).
    assert done.returncode == 2, done.stderr
    output = done.stdout + done.stderr
    assert "boston-seaport.json" in output and "missing map-expansion JSON" in output
    assert "wrote 3 samples" in done.stdout and "failed 1/2 tasks" in done.stdout
    assert len(MapCache(tmp_path / "cache")) == 3


@pytest.fixture
def small_root(tmp_path: Path) -> Path:
    root = tmp_path / "nus"
    write_nuscenes(root, num_scenes=2, samples_per_scene=2, seed=4, mask_resolution=None)
    return root


def _edit_table(root: Path, table: str, edit) -> None:
    path = root / "v1.0-mini" / f"{table}.json"
    records = json.loads(path.read_text())
    edit(records)
    path.write_text(json.dumps(records))  # Python writes NaN / Infinity, as a broken export would


def _assert_bad_input(root: Path, tmp_path: Path, capsys, *fragments: str) -> None:
    assert main(_args(root, tmp_path / "cache")) == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text
    for fragment in fragments:
        assert fragment in text


def test_a_table_that_is_not_a_list_is_named(small_root: Path, tmp_path: Path, capsys) -> None:
    (small_root / "v1.0-mini" / "sensor.json").write_text("{}")
    _assert_bad_input(small_root, tmp_path, capsys, "sensor.json", "JSON list")


def test_a_broken_sample_table_is_named(small_root: Path, tmp_path: Path, capsys) -> None:
    path = small_root / "v1.0-mini" / "sample.json"
    path.write_text(path.read_text()[:-20])
    _assert_bad_input(small_root, tmp_path, capsys, "sample.json", "not valid JSON")


@pytest.mark.parametrize("table", ["ego_pose", "calibrated_sensor"])
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_non_finite_translation_names_the_record(
    small_root: Path, tmp_path: Path, capsys, table: str, value: float
) -> None:
    tokens: list[str] = []

    def poison(records: list[dict]) -> None:
        for record in records:
            record["translation"][1] = value
            tokens.append(record["token"])

    _edit_table(small_root, table, poison)
    assert main(_args(small_root, tmp_path / "cache")) == 2
    captured = capsys.readouterr()
    assert f"{table}.json" in captured.err and "invalid pose" in captured.err
    assert any(token in captured.err for token in tokens)


def test_a_nan_map_node_names_the_node(small_root: Path, tmp_path: Path, capsys) -> None:
    for path in sorted((small_root / "maps" / "expansion").glob("*.json")):
        document = json.loads(path.read_text())
        document["node"][0]["x"] = float("nan")
        path.write_text(json.dumps(document))
    node = document["node"][0]["token"]
    _assert_bad_input(small_root, tmp_path, capsys, f"node {node}", "non-finite")


@pytest.mark.slow  # two conversions of a synthetic dataset with lane connectors (~5 s)
def test_centerline_class_leaves_the_three_classes_unchanged(tmp_path: Path, capsys) -> None:
    root = tmp_path / "nus"
    write_nuscenes(root, num_scenes=2, samples_per_scene=6, seed=3, lane_connectors=True)
    four = "divider,ped_crossing,boundary,centerline"
    assert main(_args(root, tmp_path / "three")) == 0
    assert main(_args(root, tmp_path / "four", "--classes", four)) == 0
    three_cache = MapCache(tmp_path / "three", with_mask=True)
    four_cache = MapCache(tmp_path / "four", with_mask=True)
    assert four_cache.config.classes == tuple(four.split(","))
    assert len(three_cache) == len(four_cache) == 6
    centerlines = 0
    for three, four_sample in zip(three_cache, four_cache, strict=True):
        assert three.sample_id == four_sample.sample_id
        keep = four_sample.instance_class != 3
        centerlines += int((~keep).sum())
        assert (four_sample.instance_class[keep] == three.instance_class).all()
        assert keep[: int(keep.sum())].all()  # centerlines come last
        np.testing.assert_array_equal(four_sample.instance_points[keep], three.instance_points)
        for a, b in zip(
            [p for p, k in zip(four_sample.instance_polyline, keep, strict=True) if k],
            three.instance_polyline,
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
        assert four_sample.mask.shape[0] == 4 and three.mask.shape[0] == 3
        np.testing.assert_array_equal(four_sample.mask[:3], three.mask)
        assert four_sample.mask[3].any() == (~keep).any()
    assert centerlines >= 12


FOUR_CLASSES = ("--classes", "divider,ped_crossing,boundary,centerline")


@pytest.fixture(scope="module")
def lane_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small dataset with lane connectors on one map (every scene uses it)."""
    root = tmp_path_factory.mktemp("lanes")
    write_nuscenes(
        root,
        locations=("boston-seaport",),
        num_scenes=2,
        samples_per_scene=2,
        seed=4,
        mask_resolution=None,
        lane_connectors=True,
    )
    return root


def _set_nan(record: dict, field: str, index: int) -> None:
    record[field][index] = float("nan")


@pytest.mark.parametrize(
    ("damage", "fragment"),
    [
        (lambda paths: _set_nan(paths[0], "start_pose", 1), "start_pose ["),
        (lambda paths: _set_nan(paths[0], "segment_length", 1), "not 3 finite non-negative"),
        (lambda paths: paths[0].update(radius=0), "radius 0 is not a finite positive"),
        (lambda paths: paths.__setitem__(0, {"foo": 1}), "arcline path 0 lacks start_pose"),
    ],
    ids=["nan-start-pose", "nan-segment-length", "zero-radius", "foo-record"],
)
def test_a_broken_arcline_path_names_the_map_and_the_lane(
    lane_root: Path, tmp_path: Path, capsys, damage, fragment: str
) -> None:
    root = tmp_path / "nus"
    shutil.copytree(lane_root, root)
    path = root / "maps" / "expansion" / "boston-seaport.json"
    document = json.loads(path.read_text())
    token = document["lane"][4]["token"]
    damage(document["arcline_path_3"][token])
    path.write_text(json.dumps(document))
    assert main([*_args(root, tmp_path / "cache"), *FOUR_CLASSES]) == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text
    assert f"boston-seaport.json [arcline_path_3 {token}]" in text
    assert fragment in text


def test_a_null_connectivity_record_names_the_map_and_the_lane(
    lane_root: Path, tmp_path: Path, capsys
) -> None:
    root = tmp_path / "nus"
    shutil.copytree(lane_root, root)
    path = root / "maps" / "expansion" / "boston-seaport.json"
    document = json.loads(path.read_text())
    token = document["lane"][4]["token"]
    document["connectivity"][token] = None
    path.write_text(json.dumps(document))
    assert main([*_args(root, tmp_path / "cache"), *FOUR_CLASSES]) == 2
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert "Traceback" not in text
    assert f"boston-seaport.json [connectivity {token}]" in text
    assert "connectivity entry is NoneType, not an object" in text
