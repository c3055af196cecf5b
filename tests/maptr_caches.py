"""Small synthetic nuScenes and AV2 GT caches for the MapTR compatibility tests."""

from __future__ import annotations

from pathlib import Path

from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
from mapdata.converters.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.converters.synthetic.nuscenes import write_nuscenes


def write_nuscenes_cache(root: Path) -> Path:
    """Synthetic v1.0-mini (2 scenes x 4 samples) converted into root/nus-cache."""
    dataroot = root / "nuscenes"
    write_nuscenes(dataroot, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None)
    out = root / "nus-cache"
    argv = ["--root", str(dataroot), "--version", "v1.0-mini", "--split", "mini_train"]
    assert prepare_nuscenes([*argv, "--out", str(out), "--workers", "1"]) == 0
    return out


def write_av2_cache(root: Path) -> Path:
    """Two synthetic AV2 sensor logs (4 sweeps each) converted into root/av2-cache."""
    split = root / "av2" / "val"
    write_av2_log(split, SyntheticAv2Log("log-a", seed=1, num_sweeps=4))
    write_av2_log(split, SyntheticAv2Log("log-b", seed=2, num_sweeps=4))
    out = root / "av2-cache"
    argv = ["--root", str(root / "av2"), "--split", "val", "--out", str(out), "--workers", "1"]
    assert prepare_av2(argv) == 0
    return out
