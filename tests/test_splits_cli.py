"""`mapdata splits` and `prepare_* --split-set` on the real AV2 fixture logs and a synthetic
nuScenes trainval over all four cities."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.reader import MapCache
from mapdata.cli.main import main as mapdata_main
from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
from mapdata.synthetic.nuscenes import LOCATIONS, write_nuscenes
from tests.conftest import REPO_ROOT

FAST_AV2 = ("--frames", "poses", "--hz", "1", "--workers", "1")


@pytest.fixture(scope="module")
def nuscenes_trainval(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nus") / "nuscenes"
    write_nuscenes(root, version="v1.0-trainval", locations=LOCATIONS, num_scenes=24)
    return root


@pytest.mark.parametrize("split_set", ["official", "streammapnet", "geo"])
def test_splits_report_on_synthetic_nuscenes(
    nuscenes_trainval: Path, tmp_path: Path, split_set: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "report"
    code = mapdata_main(
        [
            "splits",
            "--dataset",
            "nuscenes",
            "--root",
            str(nuscenes_trainval),
            "--version",
            "v1.0-trainval",
            "--split-set",
            split_set,
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert printed.strip().splitlines()[-1].startswith("mapdata splits:")
    report = json.loads((out / "leakage.json").read_text())
    rows = {row["split"]: row for row in report["splits"]}
    assert set(rows) == {"train", "val"}
    assert rows["train"]["samples"] + rows["val"]["samples"] == 240
    assert rows["val"]["share_within_5m"] is not None
    assert sorted(p.name for p in out.glob("*.png")) == sorted(
        f"{split_set}_{city}.png" for city in LOCATIONS
    )
    if split_set == "geo":  # disjoint by construction: no val sample near a training one
        assert rows["val"]["share_within_roi"] == 0.0
        assert rows["val"]["median_nearest_train_m"] > 67.0
        nearest = [d for ds in report["nearest_train_m"].values() for d in ds]
        assert min(nearest) > 67.0


def test_splits_report_on_the_av2_fixture(av2_sensor_val: Path, tmp_path: Path) -> None:
    root = av2_sensor_val.parent
    for split_set in ("official", "streammapnet", "geo"):
        out = tmp_path / split_set
        args = ["splits", "--dataset", "av2", "--root", str(root), "--split-set", split_set]
        assert mapdata_main([*args, "--out", str(out)]) == 0
        report = json.loads((out / "leakage.json").read_text())
        assert sum(row["scenes"] for row in report["splits"]) == (
            4 if split_set != "streammapnet" else 3  # one fixture log is in neither list
        )
        assert sorted(p.name for p in out.glob("*.png")) == [
            f"{split_set}_MIA.png",
            f"{split_set}_PIT.png",
        ]


def test_splits_refuses_bad_arguments_with_exit_2(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "mapdata.cli.main", "splits", "--dataset", "nuscenes"]
        + ["--root", str(tmp_path), "--split-set", "geo"],
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "--version" in result.stderr and "Traceback" not in result.stderr


def test_prepare_av2_geo_split_is_disjoint_and_part_of_the_identity(
    av2_sensor_val: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = av2_sensor_val.parent
    caches = {}
    for split in ("train", "val"):
        out = tmp_path / split
        args = ["--root", str(root), "--split", split, "--split-set", "geo", "--out", str(out)]
        assert prepare_av2([*args, *FAST_AV2]) == 0
        caches[split] = MapCache(out)
    logs = {s: {c[i].scene_id for i in range(len(c))} for s, c in caches.items()}
    assert logs["train"] and logs["val"] and not logs["train"] & logs["val"]
    assert logs["train"] | logs["val"] == {p.name for p in av2_sensor_val.iterdir()}
    train, val = caches["train"], caches["val"]
    train_xy = np.array([train[i].ego2global[:2, 3] for i in range(len(train))])
    for i in range(len(val)):
        xy = val[i].ego2global[:2, 3]
        assert np.min(np.linalg.norm(train_xy - xy, axis=1)) > 67.0
    manifest = json.loads((tmp_path / "val" / "manifest.json").read_text())
    assert manifest["source_options"]["split_set"] == "geo"
    capsys.readouterr()
    # Another split set into the same cache is refused (it holds other logs).
    again = ["--root", str(root), "--split", "val", "--split-set", "official"]
    assert prepare_av2([*again, "--out", str(tmp_path / "val"), *FAST_AV2]) == 2
    assert "--split-set" in capsys.readouterr().err


def test_prepare_av2_streammapnet_takes_logs_from_any_split_folder(
    av2_sensor_val: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = av2_sensor_val.parent
    out = tmp_path / "smn"
    args = ["--root", str(root), "--split", "train", "--split-set", "streammapnet"]
    assert prepare_av2([*args, "--out", str(out), *FAST_AV2]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert "listed logs of streammapnet/train" in summary  # the rest of the list is absent
    cache = MapCache(out)
    assert len({cache[i].scene_id for i in range(len(cache))}) == 3
    assert {cache[i].split for i in range(len(cache))} == {"train"}
    # No fixture log is in StreamMapNet's val list.
    args = ["--root", str(root), "--split", "val", "--split-set", "streammapnet"]
    assert prepare_av2([*args, "--out", str(tmp_path / "v"), *FAST_AV2]) == 2


def test_prepare_nuscenes_streammapnet_split(nuscenes_trainval: Path, tmp_path: Path) -> None:
    from mapdata.splits import published_splits

    wanted = set(published_splits("nuscenes", "streammapnet").names("val"))
    out = tmp_path / "val"
    args = ["--root", str(nuscenes_trainval), "--version", "v1.0-trainval", "--split", "val"]
    assert prepare_nuscenes([*args, "--split-set", "streammapnet", "--out", str(out)]) == 0
    cache = MapCache(out)
    tables = json.loads((nuscenes_trainval / "v1.0-trainval" / "scene.json").read_text())
    names = {scene["token"]: scene["name"] for scene in tables}
    converted = {names[cache[i].scene_id] for i in range(len(cache))}
    assert converted == wanted & set(names.values())
    assert converted  # the synthetic scene names include some of StreamMapNet's val
    bad = ["--split", "val_a", "--split-set", "streammapnet", "--out", str(tmp_path / "x")]
    assert prepare_nuscenes([*args[:-2], *bad]) == 2


def test_nearest_train_m_matches_the_leakage_report(
    nuscenes_trainval: Path, tmp_path: Path
) -> None:
    report_dir = tmp_path / "report"
    common = ["--root", str(nuscenes_trainval), "--version", "v1.0-trainval"]
    assert mapdata_main(["splits", "--dataset", "nuscenes", *common, "--out", str(report_dir)]) == 0
    report = json.loads((report_dir / "leakage.json").read_text())
    out = tmp_path / "val"
    assert prepare_nuscenes([*common, "--split", "val", "--nearest-train", "--out", str(out)]) == 0
    cache = MapCache(out)
    tables = json.loads((nuscenes_trainval / "v1.0-trainval" / "scene.json").read_text())
    names = {scene["token"]: scene["name"] for scene in tables}
    by_scene: dict[str, list[float]] = {}
    for i in range(len(cache)):  # rows are in time order within a scene
        sample = cache[i]
        by_scene.setdefault(names[sample.scene_id], []).append(sample.nearest_train_m)
    assert set(by_scene) == set(report["nearest_train_m"])
    for scene, distances in by_scene.items():
        assert distances == pytest.approx(report["nearest_train_m"][scene], abs=1e-3)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["source_options"]["nearest_train"] is True
