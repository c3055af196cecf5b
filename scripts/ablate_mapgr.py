"""MapGR ablation: baseline vs +GRL vs +GRL+GRG, several seeds, on the same data and steps.

    PYTHONPATH=. python scripts/ablate_mapgr.py --out /tmp/ablate --steps 800 --val-every 200 \\
        --seeds 0 1 2 [--av2-train CACHE --av2-val CACHE] --json /tmp/ablate.json

    PYTHONPATH=. python scripts/ablate_mapgr.py --input cameras --datasets nuscenes \\
        --nuscenes-train DEMO/cache/nuscenes-mini_train \\
        --nuscenes-val DEMO/cache/nuscenes-mini_val --camera-root DEMO/data/nuscenes \\
        --out /tmp/ablate-cam --steps 900 --val-every 300 --keep-in-memory

`--input cameras` trains every variant from the camera images (the preset's camera encoder and
image scale); the road scenes have no images, so it needs a cache pair with cameras
(`--nuscenes-train/--nuscenes-val`, e.g. the demo's synthetic nuScenes, or `--av2-*`).
Datasets: synthetic road scenes (`mapdata.synthetic.road_scenes`, written here: `--train` and
`--val` frames, a coarse 0.6 m raster and 10 points per instance to keep CPU steps cheap) and,
when given, a real AV2 pair of caches (e.g. three fixture logs for training, the fourth for
validation). Every run uses the `cpu-small` preset's model and learning rate with only GRL/GRG
switched, the same steps, data and seed list; runs go seed by seed, dataset by dataset, variant
by variant, so an interrupted ablation still holds whole seeds, and a finished run (its
metrics.json) is not run again. Prints a table of mean ± std of the final mAP_1 / mAP_2 over the
seeds, the median ms per training step, the parameters, and the baseline's mAP_2 at each
validation step (to see whether it has plateaued).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from mapdata.mapgr.checkpoint import METRICS_NAME
from mapdata.mapgr.config import INPUTS
from mapdata.mapgr.presets import PRESETS
from mapdata.mapgr.train import TrainConfig, train
from mapdata.synthetic.road_scenes import write_road_cache
from mapdata.types import GTConfig

PRESET = "cpu-small"
VARIANTS = {
    "baseline": {"grl": False, "grg": False},
    "+GRL": {"grl": True, "grg": False},
    "+GRL+GRG": {"grl": True, "grg": True},
}
ROADS_CONFIG = GTConfig(resolution=0.6, num_points=10)


def run_dir(out: Path, dataset: str, variant: str, seed: int, source: str = "mask") -> Path:
    slug = variant.strip("+").replace("+", "-")
    prefix = "" if source == "mask" else f"{source}-"
    return out / "runs" / f"{prefix}{dataset}-{slug}-seed{seed}"


def run_one(
    out: Path,
    dataset: str,
    caches: tuple[Path, Path],
    variant: str,
    seed: int,
    args: argparse.Namespace,
) -> dict[str, Any]:
    """Train one (dataset, variant, seed); reuse a finished run's metrics."""
    directory = run_dir(out, dataset, variant, seed, args.input)
    metrics_path = directory / METRICS_NAME
    if metrics_path.is_file():
        metrics = json.loads(metrics_path.read_text())
        if any(entry["step"] == args.steps for entry in metrics["val"]):
            return _row(_label(dataset, args.input), variant, seed, metrics)
    preset = PRESETS[PRESET]
    config = TrainConfig(
        data=str(caches[0]),
        val_data=str(caches[1]),
        out=str(directory),
        steps=args.steps,
        batch_size=preset.batch_size,
        lr=args.lr if args.lr is not None else preset.lr,
        warmup_steps=preset.warmup_steps,
        seed=seed,
        val_every=args.val_every,
        log_every=50,
        threads=args.threads,
        progress=False,
        image_scale=preset.image_scale,
        camera_root=args.camera_root,
        keep_in_memory=args.keep_in_memory,
        model=replace(preset.model, **VARIANTS[variant], input=args.input),
    )
    train(config, overwrite=True)
    row = _row(_label(dataset, args.input), variant, seed, json.loads(metrics_path.read_text()))
    print(
        f"{dataset} {variant} seed {seed}: mAP_2 {row['mAP_2']:.3f}, "
        f"{row['ms_per_step']:.0f} ms/step",
        file=sys.stderr,
        flush=True,
    )
    return row


def _label(dataset: str, source: str) -> str:
    """The table's name of a dataset: "nuscenes-cameras" for the camera input."""
    return dataset if source == "mask" else f"{dataset}-{source}"


def _row(dataset: str, variant: str, seed: int, metrics: dict[str, Any]) -> dict[str, Any]:
    last = metrics["val"][-1]
    return {
        "dataset": dataset,
        "variant": variant,
        "seed": seed,
        "parameters": metrics["parameters"],
        "ms_per_step": 1000 * metrics["seconds_per_step"],
        "mAP_1": last["mAP_1"],
        "mAP_2": last["mAP_2"],
        "curve": [(entry["step"], entry["mAP_2"]) for entry in metrics["val"]],
    }


def _mean_std(values: list[float]) -> str:
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.mean(values):.3f} ± {std:.3f}"


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: one line per dataset and variant, over the seeds it has."""
    lines = [
        "| data | variant | seeds | parameters | ms/step | mAP₁ | mAP₂ |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    datasets = list(dict.fromkeys(row["dataset"] for row in rows))
    for dataset in datasets:
        for variant in VARIANTS:
            group = [r for r in rows if r["dataset"] == dataset and r["variant"] == variant]
            if not group:
                continue
            ms = statistics.median(r["ms_per_step"] for r in group)
            lines.append(
                f"| {dataset} | {variant} | {len(group)} | {group[0]['parameters']:,} "
                f"| {ms:.0f} | {_mean_std([r['mAP_1'] for r in group])} "
                f"| {_mean_std([r['mAP_2'] for r in group])} |"
            )
    lines.append("")
    lines.append("mAP₂ at each validation step (mean over seeds):")
    for dataset in datasets:
        for variant in VARIANTS:
            curves = [
                dict(r["curve"])
                for r in rows
                if r["dataset"] == dataset and r["variant"] == variant
            ]
            if not curves:
                continue
            steps = sorted(set.intersection(*(set(c) for c in curves)))
            points = ", ".join(f"{s}: {statistics.mean(c[s] for c in curves):.3f}" for s in steps)
            lines.append(f"- {dataset} {variant}: {points}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="caches and run directories (required to train)")
    parser.add_argument("--steps", type=int, default=800, help="(default: %(default)s)")
    parser.add_argument("--val-every", type=int, default=200, help="(default: %(default)s)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="(default: 0 1 2)")
    parser.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        default=list(VARIANTS),
        help="which variants to train (default: all three)",
    )
    parser.add_argument(
        "--datasets",
        nargs="+",
        choices=("roads", "av2", "nuscenes"),
        default=["roads", "av2", "nuscenes"],
        help="which datasets to train on (default: roads, and av2 / nuscenes when given)",
    )
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default="mask",
        help="what the encoder reads: the cached mask (the control) or the camera images "
        "(default: %(default)s)",
    )
    parser.add_argument("--nuscenes-train", type=Path, help="a nuScenes training cache")
    parser.add_argument("--nuscenes-val", type=Path, help="its validation cache")
    parser.add_argument(
        "--camera-root",
        help="--input cameras: the dataset root of the images (default: the manifest's)",
    )
    parser.add_argument("--train", type=int, default=64, help="road-scene training frames")
    parser.add_argument("--val", type=int, default=32, help="road-scene validation frames")
    parser.add_argument("--av2-train", type=Path, help="an AV2 training cache (optional)")
    parser.add_argument("--av2-val", type=Path, help="its validation cache")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    parser.add_argument(
        "--lr",
        type=float,
        default=None,
        help=f"peak learning rate of every run (default: the {PRESET} preset's, "
        f"{PRESETS[PRESET].lr}; the demo trains with 1.5e-3)",
    )
    parser.add_argument(
        "--keep-in-memory",
        action="store_true",
        help="keep the training samples in memory after their first read (train_mapgr "
        "--keep-in-memory: the same batches, each image decoded once) (default: off)",
    )
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    parser.add_argument(
        "--table-from",
        type=Path,
        nargs="+",
        help="only print the table of the rows in these --json files (e.g. one per seed, run "
        "in parallel)",
    )
    args = parser.parse_args(argv)
    if args.table_from:
        print(table([row for path in args.table_from for row in json.loads(path.read_text())]))
        return 0
    if args.out is None:
        parser.error("--out is required to train")
    if (args.av2_train is None) != (args.av2_val is None):
        parser.error("--av2-train and --av2-val go together")
    if (args.nuscenes_train is None) != (args.nuscenes_val is None):
        parser.error("--nuscenes-train and --nuscenes-val go together")
    datasets: dict[str, tuple[Path, Path]] = {}
    if "roads" in args.datasets and args.input == "mask":  # road scenes have no images
        datasets["roads"] = (
            write_road_cache(args.out / "roads-train", args.train, 0, ROADS_CONFIG),
            write_road_cache(args.out / "roads-val", args.val, 1, ROADS_CONFIG, split="val"),
        )
    if args.av2_train is not None:
        datasets["av2"] = (args.av2_train, args.av2_val)
    if args.nuscenes_train is not None:
        datasets["nuscenes"] = (args.nuscenes_train, args.nuscenes_val)
    datasets = {name: caches for name, caches in datasets.items() if name in args.datasets}
    if not datasets:
        parser.error("no dataset to train on (--input cameras needs --nuscenes-* or --av2-*)")
    rows = []
    for seed in args.seeds:
        for dataset, caches in datasets.items():
            for variant in args.variants:
                rows.append(run_one(args.out, dataset, caches, variant, seed, args))
                if args.json:
                    args.json.write_text(json.dumps(rows, indent=2))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
