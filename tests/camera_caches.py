"""Small synthetic nuScenes and AV2 datasets with rendered cameras, converted into caches, for
the camera reader's and the camera pictures' tests."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mapdata.cli import prepare_av2, prepare_nuscenes
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.synthetic.camera_render import ImageSettings
from mapdata.synthetic.nuscenes import write_nuscenes

NUS_VERSION = "v1.0-mini"


@dataclass(frozen=True)
class CameraCaches:
    nus_root: Path
    nus_cache: Path  # mini_val
    av2_root: Path  # the folder holding the split folder
    av2_cache: Path


def write_camera_caches(out: Path) -> CameraCaches:
    """nuScenes: 2 scenes x 4 samples at 0.25 of 1600 x 900; AV2: one log of 3 sweeps at 0.2
    of the native sizes. Both with all their cameras, converted with the CLIs."""
    nus = write_nuscenes(
        out / "nus",
        version=NUS_VERSION,
        seed=3,
        num_scenes=2,
        samples_per_scene=4,
        images=ImageSettings(scale=0.25),
        mask_resolution=None,
    )
    nus_cache = out / "cache-nus"
    argv = ["--root", str(nus.root), "--version", NUS_VERSION, "--split", "mini_val"]
    assert prepare_nuscenes.main([*argv, "--out", str(nus_cache), "--workers", "1"]) == 0
    log = SyntheticAv2Log("log-cam", seed=4, num_sweeps=3, images=ImageSettings(scale=0.2))
    split = write_av2_split(out / "av2", "val", [log])
    av2_cache = out / "cache-av2"
    argv = ["--root", str(split.parent), "--split", "val", "--out", str(av2_cache)]
    assert prepare_av2.main([*argv, "--workers", "1"]) == 0
    return CameraCaches(Path(nus.root), nus_cache, split.parent, av2_cache)
