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
# Re-pinned at issue 21 (crossing and boundary vertex sequences of the baseline's chain).
NUSCENES_SYNTHETIC_HASH = "fac1a415d087c6d7061232aba2db23c1ead8f660cf815f7d7bd4222ab24b957b"
# Re-pinned by issue 21 (item 5): the synthetic logs gained a pose row at every lidar and camera
# timestamp and the converter takes it, instead of the nearest stream row up to 2.5 ms away:
# the 12 samples' poses move by <= 1 cm, so all 60 instances (<= 1 cm) and the 84 camera poses.
AV2_SYNTHETIC_HASH = "96ffdd1ed5260fd13c9efab05de9e107cb861c740cabee34dbf88ec57ebf3f38"
# Pinned from main at 584ab39 (before the batched centerline chaining of issue 15), re-pinned
# at issue 21 (crossing and boundary vertex sequences; centerlines and dividers unchanged).
NUSCENES_CENTERLINE_HASH = "ce8f26d969b447c64b1d82de6fc9cb3330c8d1e0b46381e92a34ed06f560f59c"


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
