"""Benchmark: camera inputs of `MapDataset(..., cameras=CameraConfig())` against a plain
per-image `PIL.Image.open` + resize loader, in the same run: samples/s with every camera.

Writes a synthetic nuScenes dataset with its six cameras rendered at the native 1600 x 900
(`--image-scale 1`), converts its mini_val split, then reads every sample through a
DataLoader (batch size 4) with 1 and 2 workers at the default camera size (x0.5: 800 x 450):

- `mapdata`: `MapDataset(cache, cameras=CameraConfig())` (batched `__getitems__`, reduced
  JPEG decoding straight to 1/2 size, one [B, N, 3, H, W] array per batch);
- `PIL`: the same samples and matrices (`CameraReader.geometry`), each image read with
  `PIL.Image.open(path).convert("RGB").resize(size, BILINEAR)` per sample, stacked by torch's
  default collate.

Persistent workers; a first untimed pass starts them; medians over `--repeats` passes.

    PYTHONPATH=. python scripts/bench_cameras.py [--scenes 4] [--samples-per-scene 10] [--quick]
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchlib import bench_parser, parse_args, run
from PIL import Image
from torch.utils.data import DataLoader, Dataset

from mapdata import CameraConfig, MapDataset
from mapdata.cache.reader import MapCache
from mapdata.cameras.source import CameraSource
from mapdata.cli import prepare_nuscenes
from mapdata.synthetic.camera_render import ImageSettings
from mapdata.synthetic.nuscenes import write_nuscenes

QUICK_ARGS = ("--scenes", "2", "--samples-per-scene", "12", "--repeats", "1")
VERSION = "v1.0-mini"
BATCH_SIZE = 4


class PilLoader(Dataset):
    """The straightforward loader: per sample, per image, PIL open + convert + resize."""

    def __init__(self, cache_dir: Path) -> None:
        self.source = CameraSource(cache_dir, CameraConfig())
        self.cache = MapCache(cache_dir, columns=["cameras", "ego2global", "lidar2ego"])

    def __len__(self) -> int:
        return len(self.cache)

    def __getitem__(self, index: int) -> dict[str, Any]:
        geometry = self.source.geometry(index)
        scale = self.source.reader.scale
        records = self.source.reader.records(self.source.cache[index])
        images = []
        for record, path in zip(records, geometry.paths, strict=True):
            size = (round(record.width * scale), round(record.height * scale))
            with Image.open(path) as image:
                resized = image.convert("RGB").resize(size, Image.Resampling.BILINEAR)
            images.append(np.asarray(resized).transpose(2, 0, 1))
        return {
            "images": torch.from_numpy(np.stack(images)),
            "cam_intrinsics": torch.from_numpy(geometry.cam_intrinsics),
            "cam2ego": torch.from_numpy(geometry.cam2ego),
            "ego2img": torch.from_numpy(geometry.ego2img),
            "ground_z": torch.tensor(geometry.ground_z, dtype=torch.float32),
        }


def _samples_per_second(dataset: Dataset, collate: Any, workers: int, repeats: int) -> float:
    """Median samples/s of `repeats` timed passes, after one untimed pass that starts the
    (persistent) workers."""
    loader = DataLoader(
        dataset,
        batch_size=BATCH_SIZE,
        num_workers=workers,
        collate_fn=collate,
        persistent_workers=True,
    )
    rates = []
    for index in range(repeats + 1):
        start, count = time.perf_counter(), 0
        for batch in loader:
            count += len(batch["images"])
        if index:
            rates.append(count / (time.perf_counter() - start))
    return float(np.median(rates))


def _prepare(out: Path, args) -> tuple[Path, str]:
    info = write_nuscenes(
        out / "nus",
        version=VERSION,
        num_scenes=args.scenes,
        samples_per_scene=args.samples_per_scene,
        images=ImageSettings(scale=args.image_scale),
        mask_resolution=None,
    )
    cache = out / "cache"
    argv = ["--root", str(info.root), "--version", VERSION, "--split", "mini_val"]
    code = prepare_nuscenes.main([*argv, "--out", str(cache), "--workers", "1"])
    if code != 0:
        raise SystemExit(code)
    first = MapCache(cache)[0].cameras[0]
    return cache, f"{first.width} x {first.height}"


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--scenes", type=int, default=4, help="synthetic nuScenes scenes")
    parser.add_argument("--samples-per-scene", type=int, default=10)
    parser.add_argument(
        "--image-scale", type=float, default=1.0, help="rendered size / 1600 x 900 (default 1)"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--markdown", action="store_true", help="a Markdown table")
    args = parse_args(parser, argv, QUICK_ARGS)
    out = Path(tempfile.mkdtemp(prefix="bench_cameras_"))
    try:
        cache, recorded = _prepare(out, args)
        ours = MapDataset(cache, cameras=CameraConfig())
        baseline = PilLoader(cache)
        width, height = ours[0].cameras.image_size
        rows = []
        for workers in (1, 2):
            rates = {
                name: _samples_per_second(ds, collate, workers, args.repeats)
                for name, ds, collate in (
                    ("mapdata", ours, ours.collate),
                    ("PIL", baseline, None),
                )
            }
            rows.append((workers, rates["mapdata"], rates["PIL"]))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    print(
        f"{len(ours)} samples x 6 cameras, recorded {recorded}, returned {width} x {height}, "
        f"batch {BATCH_SIZE}, median of {args.repeats}"
    )
    if args.markdown:
        print("\n| workers | mapdata samples/s | PIL samples/s | ratio |\n|---:|---:|---:|---:|")
    for workers, ours_rate, pil_rate in rows:
        ratio = ours_rate / pil_rate
        if args.markdown:
            print(f"| {workers} | {ours_rate:.1f} | {pil_rate:.1f} | {ratio:.2f}x |")
        else:
            print(
                f"workers {workers}: mapdata {ours_rate:.1f} samples/s, PIL {pil_rate:.1f} "
                f"samples/s, {ratio:.2f}x"
            )
    return 0


if __name__ == "__main__":
    run(main)
