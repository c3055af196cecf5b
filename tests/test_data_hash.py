"""Pinned data hashes of real conversions: refactors must leave the GT bit-identical.

The hashes cover the data columns (docs/design.md, "Cache format"), row by row in cache order,
not the Parquet bytes or the manifest, so a format-version bump that only adds columns or
metadata keeps them. A change here means the GT changed: justify it in the commit and docs.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
from tests.reference.hashing import cache_data_hash

# Pinned from main at 8aaee6f (before the layout refactor of issue 13).
AV2_FIXTURE_HASH = "24c90cc2bfabe5249c65c2d6efa8358b55da97dc584bdc2ba050b59370f63db8"
NUSCENES_SYNTHETIC_HASH = "a1b8e86babc9e9bea230bb1be47e8276135571862c34d04dd310a76bfaaa3ecd"
AV2_SYNTHETIC_HASH = "f6d5de69f723784708fac75b3e0b9c2c84f05841855bc78ec27d44350ab6083b"
# Pinned from main at 584ab39 (before the batched centerline chaining of issue 15).
NUSCENES_CENTERLINE_HASH = "c0dbdb2650385b1b1a535b8b771096472caf131993f6dff8f32463f05f5d600d"


@pytest.mark.fixtures
@pytest.mark.slow  # converts 640 real frames (~2 s)
def test_av2_fixture_conversion_is_pinned(av2_sensor_val: Path, tmp_path: Path) -> None:
    out = tmp_path / "av2"
    argv = ["--root", str(av2_sensor_val.parent), "--split", "val", "--out", str(out)]
    argv += ["--frames", "poses", "--hz", "10", "--workers", "1", "--shard-size", "200"]
    assert prepare_av2(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["num_samples"] == 640
    assert cache_data_hash(out) == AV2_FIXTURE_HASH


@pytest.mark.slow  # writes and converts a synthetic nuScenes dataset (~2 s)
def test_synthetic_nuscenes_conversion_is_pinned(tmp_path: Path) -> None:
    from mapdata.synthetic.nuscenes import write_nuscenes

    root = tmp_path / "nus"
    write_nuscenes(root, num_scenes=6, samples_per_scene=8, seed=21, mask_resolution=None)
    out = tmp_path / "cache"
    argv = ["--root", str(root), "--version", "v1.0-mini", "--split", "mini_train"]
    argv += ["--out", str(out), "--workers", "1", "--shard-size", "16"]
    assert prepare_nuscenes(argv) == 0
    assert cache_data_hash(out) == NUSCENES_SYNTHETIC_HASH


@pytest.mark.slow  # writes and converts a synthetic nuScenes dataset with lanes (~2 s)
def test_synthetic_nuscenes_four_class_conversion_is_pinned(tmp_path: Path) -> None:
    from mapdata.synthetic.nuscenes import write_nuscenes

    root = tmp_path / "nus"
    write_nuscenes(
        root, num_scenes=6, samples_per_scene=8, seed=21, mask_resolution=None, lane_connectors=True
    )
    out = tmp_path / "cache"
    argv = ["--root", str(root), "--version", "v1.0-mini", "--split", "mini_train"]
    argv += ["--out", str(out), "--workers", "1", "--shard-size", "16"]
    argv += ["--classes", "divider,ped_crossing,boundary,centerline"]
    assert prepare_nuscenes(argv) == 0
    assert cache_data_hash(out) == NUSCENES_CENTERLINE_HASH


def test_synthetic_av2_sensor_conversion_is_pinned(tmp_path: Path) -> None:
    from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split

    specs = [SyntheticAv2Log(f"log-{seed}", seed=seed, num_sweeps=6) for seed in (5, 6)]
    write_av2_split(tmp_path / "av2", "val", specs)
    out = tmp_path / "cache"
    argv = ["--root", str(tmp_path / "av2"), "--split", "val", "--out", str(out)]
    assert prepare_av2([*argv, "--workers", "1", "--shard-size", "5"]) == 0
    assert cache_data_hash(out) == AV2_SYNTHETIC_HASH
