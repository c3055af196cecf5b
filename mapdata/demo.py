"""`mapdata demo`: the whole pipeline on built-in synthetic data, in a few minutes on a laptop.

Writes a synthetic nuScenes dataset (official layout, loaded by the real devkit) and a
synthetic Argoverse 2 split (sensor layout, read with the real av2 package), both with camera
images rendered from their maps (`mapdata.synthetic.camera_render`), converts both
with `prepare_nuscenes` / `prepare_av2`, trains MapGR's CPU preset (`cpu-small`) from the six
rendered nuScenes cameras with the demo's overrides (`DEMO_TRAIN_OPTIONS`), evaluates its
predictions with `evaluate_map`, renders pictures with `mapdata show`, and prints where
everything is. Each step is the same function call as its command line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2

from mapdata.cli import evaluate_map, prepare_av2, prepare_nuscenes, show, train_mapgr
from mapdata.mapgr.presets import PRESETS
from mapdata.synthetic import av2_images, nuscenes_images
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.synthetic.nuscenes import write_nuscenes

NUSCENES_VERSION = "v1.0-mini"
# The MapGR preset the demo trains: small enough to learn visibly in minutes on a CPU.
DEMO_PRESET = "cpu-small"
# The demo's train_mapgr options over the preset: MapGR reads the rendered camera images
# (`--input cameras`, images at the preset's 1/4 of 640 x 360) and a peak lr of 1.5e-3, the
# best of 1e-3 ... 4e-3 for this decoder (docs/mapgr.md).
DEMO_TRAIN_OPTIONS = ("--input", "cameras", "--lr", "1.5e-3")
# Training steps: from the cameras, mAP_2 on mini_val is 0.163 / 0.287 / 0.316 / 0.320 at
# 300 / 600 / 900 / 1,200 steps (docs/mapgr.md has the curve and the time).
DEMO_STEPS = 1200
# The nuScenes mini_val frame the demo pictures: one with pedestrian crossings.
DEMO_PICTURE_INDEX = 20


def _step(title: str, command: Callable[[list[str]], int], argv: list[str]) -> None:
    """Run one command-line step; stop the demo with its exit code if it fails."""
    print(f"\n== {title}\n$ {command.__module__.rsplit('.', 1)[-1]} {' '.join(argv)}", flush=True)
    code = command(argv)
    if code != 0:
        raise SystemExit(code)


def _image_size(folder: Path) -> str:
    """ "W x H" of the first image in `folder` (what the writer rendered)."""
    height, width = cv2.imread(str(min(folder.glob("*.jpg")))).shape[:2]
    return f"{width} x {height}"


def _write_datasets(out: Path, seed: int) -> tuple[Path, Path]:
    print("== writing synthetic datasets", flush=True)
    nuscenes = write_nuscenes(
        out / "data" / "nuscenes",
        version=NUSCENES_VERSION,
        seed=seed,
        num_scenes=8,
        samples_per_scene=20,
        images=nuscenes_images.DEFAULT_IMAGES,
    )
    scenes = sum(len(names) for names in nuscenes.scene_names.values())
    print(
        f"nuScenes: {nuscenes.num_samples} samples in {scenes} scenes at {nuscenes.root}, "
        f"six rendered cameras each ({_image_size(nuscenes.root / 'samples' / 'CAM_FRONT')})"
    )
    logs = [
        SyntheticAv2Log(
            f"demo-log-{i:02d}",
            seed=seed + i,
            city=city,
            num_sweeps=30,
            images=av2_images.DEFAULT_IMAGES,
        )
        for i, city in enumerate(["PIT", "MIA"])
    ]
    av2_split = write_av2_split(out / "data" / "av2", "val", logs)
    side = av2_split / logs[0].log_id / "sensors" / "cameras" / "ring_side_left"
    print(
        f"Argoverse 2: {len(logs)} sensor logs at {av2_split}, seven rendered ring cameras "
        f"at 20 Hz ({_image_size(side)})"
    )
    return nuscenes.root, av2_split.parent


def run_demo(out: Path, steps: int, workers: int, seed: int, threads: int = 0) -> dict[str, Path]:
    """Run every stage; returns the paths a user looks at next."""
    nuscenes_root, av2_root = _write_datasets(out, seed)
    caches = {
        "nuscenes_train": out / "cache" / "nuscenes-mini_train",
        "nuscenes_val": out / "cache" / "nuscenes-mini_val",
        "av2_val": out / "cache" / "av2-val",
    }
    common = ["--workers", str(workers), "--overwrite"]
    for split in ("mini_train", "mini_val"):
        _step(
            f"prepare_nuscenes ({split})",
            prepare_nuscenes.main,
            [
                "--root",
                str(nuscenes_root),
                "--version",
                NUSCENES_VERSION,
                "--split",
                split,
                "--out",
                str(caches[f"nuscenes_{split.removeprefix('mini_')}"]),
                *common,
            ],
        )
    _step(
        "prepare_av2 (val, sensor frames)",
        prepare_av2.main,
        ["--root", str(av2_root), "--split", "val", "--out", str(caches["av2_val"]), *common],
    )
    run_dir = out / "runs" / "mapgr"
    _step(
        f"train_mapgr from the six synthetic cameras (preset {DEMO_PRESET}: "
        f"{PRESETS[DEMO_PRESET].description}; demo options {' '.join(DEMO_TRAIN_OPTIONS)})",
        train_mapgr.main,
        [
            "--data",
            str(caches["nuscenes_train"]),
            "--val-data",
            str(caches["nuscenes_val"]),
            "--out",
            str(run_dir),
            "--preset",
            DEMO_PRESET,
            "--steps",
            str(steps),
            "--seed",
            str(seed),
            "--threads",
            str(threads),
            "--overwrite",
            "--camera-root",
            str(nuscenes_root),
            *DEMO_TRAIN_OPTIONS,
        ],
    )
    predictions = sorted((run_dir / "predictions").glob("*.parquet"))[-1]
    metrics = out / "eval" / "nuscenes-mini_val.json"
    metrics.parent.mkdir(parents=True, exist_ok=True)
    _step(
        "evaluate_map",
        evaluate_map.main,
        ["--gt", str(caches["nuscenes_val"]), "--pred", str(predictions), "--json", str(metrics)],
    )
    pictures = out / "pictures"
    pictures.mkdir(parents=True, exist_ok=True)
    _step(
        "mapdata show (nuScenes val sample with predictions)",
        show.main,
        [
            str(caches["nuscenes_val"]),
            "--index",
            str(DEMO_PICTURE_INDEX),
            "--pred",
            str(predictions),
            "--score-threshold",
            "0.1",
            "--out",
            str(pictures / f"nuscenes_val_{DEMO_PICTURE_INDEX}_pred.png"),
        ],
    )
    _step(
        "mapdata show (AV2 sample)",
        show.main,
        [str(caches["av2_val"]), "--index", "0", "--out", str(pictures / "av2_val_0.png")],
    )
    return {
        **caches,
        "run": run_dir,
        "predictions": predictions,
        "metrics": metrics,
        "pictures": pictures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mapdata demo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("mapdata-demo"),
        help="output folder (default: %(default)s)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=DEMO_STEPS,
        help=f"MapGR training steps of the {DEMO_PRESET} preset (default: %(default)s)",
    )
    parser.add_argument(
        "--workers", type=int, default=2, help="conversion processes (default: %(default)s)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of data and training (default: 0)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch CPU threads of the training; 0: one per core. One thread is the measured "
        "setting (deterministic, and faster on a busy machine) (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        paths = run_demo(args.out.resolve(), args.steps, args.workers, args.seed, args.threads)
    except SystemExit as stop:
        print(f"demo stopped: a step failed with exit code {stop.code}", file=sys.stderr)
        return int(stop.code or 1)
    result = json.loads(paths["metrics"].read_text())
    print("\n== where everything is")
    for name, path in paths.items():
        print(f"  {name:16s} {path}")
    print(
        f"demo done in {time.perf_counter() - start:.0f} s: nuScenes mini_val "
        f"mAP_2 {result['mAP_2']:.3f}, mAP_1 {result['mAP_1']:.3f} after {args.steps} steps "
        f"of the {DEMO_PRESET} preset from the camera images ({' '.join(DEMO_TRAIN_OPTIONS)}; "
        "docs/mapgr.md has the paper-size schedule)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
