"""`mapdata demo`: the whole pipeline on built-in synthetic data, in a few minutes on a laptop.

Writes a synthetic nuScenes dataset (official layout, loaded by the real devkit) and a
synthetic Argoverse 2 split (sensor layout, read with the real av2 package), both with camera
images rendered from their maps (`mapdata.synthetic.camera_render`), converts both
with `prepare_nuscenes` / `prepare_av2`, trains MapGR's CPU preset (`cpu-small`) from the six
rendered nuScenes cameras with the demo's overrides (`DEMO_TRAIN_OPTIONS`), evaluates its
predictions with `evaluate_map`, renders pictures with `mapdata show`, goes through the MapTR
code base's files (`export_maptr`, a results file in MapTR's format, `import_maptr_results`,
`evaluate_map`), and prints where everything is. Each stage is one entry of `STAGES` and calls
the same functions as the command lines.

The trainer reads the camera images (`--input cameras`: a small image backbone and inverse
perspective mapping of the ground plane onto the BEV, docs/mapgr.md); `--input mask`, a copy of
the cached GT mask, stays the cheap control.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from mapdata.cache.reader import MapCache
from mapdata.cli import (
    evaluate_map,
    export_maptr,
    import_maptr_results,
    prepare_av2,
    prepare_nuscenes,
    show,
    train_mapgr,
)
from mapdata.compat.maptr_results_writer import write_maptr_results
from mapdata.eval import read_predictions
from mapdata.mapgr.presets import PRESETS
from mapdata.synthetic import av2_images, nuscenes_images
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.synthetic.nuscenes import write_nuscenes

NUSCENES_VERSION = "v1.0-mini"
# The MapGR preset the demo trains: small enough to learn visibly in minutes on a CPU.
DEMO_PRESET = "cpu-small"
# The demo's train_mapgr options over the preset: MapGR reads the rendered camera images
# (`--input cameras`, at the preset's 1/4 of 640 x 360) with the peak lr chosen for this decoder
# on the mask input (docs/mapgr.md, "The demo's training stage"); the 120 training frames are
# read and decoded once and then kept in memory (`--keep-in-memory`, about 40 MB: the same
# batches, 31-40 ms less CPU per step).
DEMO_TRAIN_OPTIONS = ("--input", "cameras", "--lr", "1.5e-3", "--keep-in-memory")
# Training steps: 1,200 reach mAP_2 0.325 on mini_val; a 1,000-step schedule reached only
# 0.291, under the floor of 0.3, so the demo keeps 1,200: 6:41 on two idle cores, inside its 7
# minutes (docs/mapgr.md has the time per stage, the profile and the learning curve).
DEMO_STEPS = 1200
# The nuScenes mini_val frame the demo pictures: one with pedestrian crossings.
DEMO_PICTURE_INDEX = 20


@dataclass
class DemoRun:
    """What the stages share: the options, and the paths each stage leaves for the next ones
    (and for the final listing, in insertion order)."""

    out: Path
    steps: int
    workers: int
    seed: int
    threads: int
    paths: dict[str, Path] = field(default_factory=dict)


def run_command(title: str, command: Callable[[list[str]], int], argv: list[str]) -> None:
    """Run one command line's `main`; stop the demo with its exit code if it fails."""
    print(f"\n== {title}\n$ {command.__module__.rsplit('.', 1)[-1]} {' '.join(argv)}", flush=True)
    code = command(argv)
    if code != 0:
        raise SystemExit(code)


def _image_size(folder: Path) -> str:
    """ "W x H" of the first image in `folder` (what the writer rendered)."""
    height, width = cv2.imread(str(min(folder.glob("*.jpg")))).shape[:2]
    return f"{width} x {height}"


def _write_av2(out: Path, seed: int) -> tuple[Path, list[str]]:
    """The synthetic AV2 val split (2 sensor logs); its folder and log ids."""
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
    return write_av2_split(out / "data" / "av2", "val", logs), [log.log_id for log in logs]


def write_datasets(run: DemoRun) -> None:
    """The synthetic nuScenes (8 scenes: 6 mini_train, 2 mini_val) and AV2 (2 val logs), with
    camera images rendered from their maps; with two or more workers the AV2 split is written
    in a second process meanwhile (the two writers are independent and seeded)."""
    print("== writing synthetic datasets", flush=True)
    with ExitStack() as stack:
        av2_job: Future[tuple[Path, list[str]]] | None = None
        if run.workers > 1:
            pool = stack.enter_context(
                ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            )
            av2_job = pool.submit(_write_av2, run.out, run.seed)
        nuscenes = write_nuscenes(
            run.out / "data" / "nuscenes",
            version=NUSCENES_VERSION,
            seed=run.seed,
            num_scenes=8,
            samples_per_scene=20,
            images=nuscenes_images.DEFAULT_IMAGES,
        )
        av2_split, log_ids = _write_av2(run.out, run.seed) if av2_job is None else av2_job.result()
    scenes = sum(len(names) for names in nuscenes.scene_names.values())
    print(
        f"nuScenes: {nuscenes.num_samples} samples in {scenes} scenes at {nuscenes.root}, "
        f"six rendered cameras each ({_image_size(nuscenes.root / 'samples' / 'CAM_FRONT')})"
    )
    side = av2_split / log_ids[0] / "sensors" / "cameras" / "ring_side_left"
    print(
        f"Argoverse 2: {len(log_ids)} sensor logs at {av2_split}, seven rendered ring cameras "
        f"at 20 Hz ({_image_size(side)})"
    )
    run.paths["nuscenes_root"] = nuscenes.root
    run.paths["av2_root"] = av2_split.parent


def convert(run: DemoRun) -> None:
    """Three caches: nuScenes mini_train and mini_val, AV2 val (sensor frames)."""
    common = ["--workers", str(run.workers), "--overwrite"]
    for split in ("mini_train", "mini_val"):
        cache = run.out / "cache" / f"nuscenes-{split}"
        root = str(run.paths["nuscenes_root"])
        run_command(
            f"prepare_nuscenes ({split})",
            prepare_nuscenes.main,
            ["--root", root, "--version", NUSCENES_VERSION, "--split", split]
            + ["--out", str(cache), *common],
        )
        run.paths[f"nuscenes_{split.removeprefix('mini_')}"] = cache
    cache = run.out / "cache" / "av2-val"
    run_command(
        "prepare_av2 (val, sensor frames)",
        prepare_av2.main,
        ["--root", str(run.paths["av2_root"]), "--split", "val", "--out", str(cache), *common],
    )
    run.paths["av2_val"] = cache


def train(run: DemoRun) -> None:
    """MapGR `cpu-small` from the cameras of mini_train, validated on mini_val; keeps the last
    predictions."""
    run_dir = run.out / "runs" / "mapgr"
    run_command(
        f"train_mapgr from the six synthetic cameras (preset {DEMO_PRESET}: "
        f"{PRESETS[DEMO_PRESET].description}; demo options {' '.join(DEMO_TRAIN_OPTIONS)})",
        train_mapgr.main,
        ["--data", str(run.paths["nuscenes_train"]), "--val-data", str(run.paths["nuscenes_val"])]
        + ["--out", str(run_dir), "--preset", DEMO_PRESET, "--steps", str(run.steps)]
        + ["--seed", str(run.seed), "--threads", str(run.threads), "--overwrite"]
        + ["--camera-root", str(run.paths["nuscenes_root"]), *DEMO_TRAIN_OPTIONS],
    )
    run.paths["run"] = run_dir
    run.paths["predictions"] = sorted((run_dir / "predictions").glob("*.parquet"))[-1]


def evaluate(run: DemoRun) -> None:
    """Chamfer AP of the predictions on mini_val."""
    metrics = run.out / "eval" / "nuscenes-mini_val.json"
    metrics.parent.mkdir(parents=True, exist_ok=True)
    run_command(
        "evaluate_map",
        evaluate_map.main,
        ["--gt", str(run.paths["nuscenes_val"]), "--pred", str(run.paths["predictions"])]
        + ["--json", str(metrics)],
    )
    run.paths["metrics"] = metrics


def pictures(run: DemoRun) -> None:
    """GT and predictions side by side (default score threshold), the same drawn into the
    sample's cameras, and one AV2 sample."""
    folder = run.out / "pictures"
    folder.mkdir(parents=True, exist_ok=True)
    predicted = folder / f"nuscenes_val_{DEMO_PICTURE_INDEX}_pred.png"
    run_command(
        "mapdata show (a nuScenes mini_val sample: GT and predictions side by side)",
        show.main,
        [str(run.paths["nuscenes_val"]), "--index", str(DEMO_PICTURE_INDEX)]
        + ["--pred", str(run.paths["predictions"]), "--side-by-side", "--out", str(predicted)],
    )
    cameras = folder / f"nuscenes_val_{DEMO_PICTURE_INDEX}_cameras.png"
    run_command(
        "mapdata show --cameras (the same sample drawn into its six camera images)",
        show.main,
        [str(run.paths["nuscenes_val"]), "--index", str(DEMO_PICTURE_INDEX)]
        + ["--pred", str(run.paths["predictions"]), "--cameras", "--out", str(cameras)],
    )
    av2 = folder / "av2_val_0.png"
    run_command(
        "mapdata show (AV2 sample)",
        show.main,
        [str(run.paths["av2_val"]), "--index", "0", "--out", str(av2)],
    )
    run.paths["picture_predictions"] = predicted
    run.paths["picture_cameras"] = cameras
    run.paths["picture_av2"] = av2


def maptr_round_trip(run: DemoRun) -> None:
    """What a MapTR-family user does: the info pickle a MapTR config trains from, then the
    model's results file (here written from the demo's predictions, in MapTR's format) back
    into predictions and through `evaluate_map`: the same mAP as the direct evaluation."""
    folder = run.out / "maptr"
    gt = run.paths["nuscenes_val"]
    infos = folder / "nuscenes_map_infos_mini_val.pkl"
    folder.mkdir(parents=True, exist_ok=True)
    run_command(
        "export_maptr (the info pickle a MapTR config reads)",
        export_maptr.main,
        ["--cache", str(gt), "--root", str(run.paths["nuscenes_root"]), "--out", str(infos)]
        + ["--no-progress"],
    )
    cache = MapCache(gt, columns=["sample_id"])
    results = folder / "nuscmap_results.json"
    write_maptr_results(
        results, read_predictions(run.paths["predictions"]), "nuscenes", cache.config
    )
    print(f"\n== a MapTR-format results file of the demo's predictions\n{results}")
    imported = folder / "predictions_from_maptr.parquet"
    run_command(
        "import_maptr_results",
        import_maptr_results.main,
        ["--results", str(results), "--gt", str(gt), "--out", str(imported)],
    )
    metrics = folder / "eval_from_maptr.json"
    run_command(
        "evaluate_map (the imported predictions)",
        evaluate_map.main,
        ["--gt", str(gt), "--pred", str(imported), "--json", str(metrics)],
    )
    run.paths.update(
        maptr_infos=infos, maptr_results=results, maptr_predictions=imported, maptr_metrics=metrics
    )


# The demo's stages, in order; a stage reads the paths earlier ones left in `DemoRun.paths`.
STAGES: tuple[tuple[str, Callable[[DemoRun], None]], ...] = (
    ("datasets", write_datasets),
    ("convert", convert),
    ("train", train),
    ("evaluate", evaluate),
    ("pictures", pictures),
    ("maptr", maptr_round_trip),
)


def _cpu_seconds() -> float:
    """CPU time (user + system) of this process and of its finished child processes (the
    conversion workers, the AV2 writer)."""
    own, children = (
        resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run_demo(out: Path, steps: int, workers: int, seed: int, threads: int = 0) -> dict[str, Path]:
    """Run every stage; returns the paths a user looks at next. Prints each stage's wall and
    CPU time at the end (CPU over wall above 1: the stage used both cores)."""
    run = DemoRun(out, steps, workers, seed, threads)
    times = []
    for name, stage in STAGES:
        wall, cpu = time.perf_counter(), _cpu_seconds()
        stage(run)
        times.append((name, time.perf_counter() - wall, _cpu_seconds() - cpu))
    print("\n== time per stage (wall / CPU seconds)")
    print("  " + ", ".join(f"{name} {wall:.0f} / {cpu:.0f}" for name, wall, cpu in times))
    return run.paths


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
    if args.steps < 1 or args.workers < 1 or args.threads < 0:
        print("mapdata demo: --steps and --workers must be >= 1, --threads >= 0", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        paths = run_demo(args.out.resolve(), args.steps, args.workers, args.seed, args.threads)
    except SystemExit as stop:
        print(f"demo stopped: a step failed with exit code {stop.code}", file=sys.stderr)
        return int(stop.code or 1)
    result = json.loads(paths["metrics"].read_text())
    via_maptr = json.loads(paths["maptr_metrics"].read_text())
    print("\n== where everything is")
    for name, path in paths.items():
        print(f"  {name:20s} {path}")
    print(
        f"demo done in {time.perf_counter() - start:.0f} s: nuScenes mini_val "
        f"mAP_2 {result['mAP_2']:.3f}, mAP_1 {result['mAP_1']:.3f} after {args.steps} steps "
        f"of the {DEMO_PRESET} preset from the six camera images ({' '.join(DEMO_TRAIN_OPTIONS)}); "
        f"through MapTR's results format: mAP_2 "
        f"{via_maptr['mAP_2']:.3f} (docs/mapgr.md has the paper-size schedule)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
