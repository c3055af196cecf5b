"""MapGR ablation: baseline vs +GRL vs +GRL+GRG on the same cached data and steps.

    PYTHONPATH=. python scripts/ablate_mapgr.py --out /tmp/ablate [--steps 300] [--train 32]

Writes two small caches of synthetic road scenes of our own (straight or gently curved roads
with a divider, two boundaries and an optional pedestrian crossing, at random headings and
offsets) through `mapdata.sample.make_sample` and the cache writer, trains the three variants
with one seed and one (small, CPU) model size, and prints a table of mAP_1, mAP_2, parameter
counts (also at the paper's size), and the median time of a training step and of an inference
forward, measured with the three variants interleaved; `--json` writes it too.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import torch

from mapdata.cache.writer import CacheWriter
from mapdata.geometry import line_parts, roi_box
from mapdata.mapgr.config import LossConfig, ModelConfig
from mapdata.mapgr.data import CacheData
from mapdata.mapgr.degrade import DegradeConfig
from mapdata.mapgr.losses import mapgr_loss
from mapdata.mapgr.model import build_model, count_parameters
from mapdata.mapgr.train import TrainConfig, add_degraded_mask, batch_to_device, train
from mapdata.sample import make_sample
from mapdata.types import GTConfig, MapClass, MapInstance, MapSample

# The CPU-sized model of the ablation (the paper's sizes are ModelConfig's defaults).
SMALL_MODEL = ModelConfig(
    embed_dims=64,
    num_queries=12,
    num_layers=6,
    num_heads=4,
    ffn_dims=128,
    dropout=0.0,
    encoder_channels=32,
    grl_hidden=512,
    grl_map_size=(50, 25),
    grl_cnn_channels=32,
    grg_pool_size=(25, 13),
    grg_embed_dims=64,
)
VARIANTS = {
    "baseline": {"grl": False, "grg": False},
    "+GRL": {"grl": True, "grg": False},
    "+GRL+GRG": {"grl": True, "grg": True},
}


def road_scene(
    rng: np.random.Generator, config: GTConfig, crossing_probability: float = 0.7
) -> list[MapInstance]:
    """One synthetic frame: a road through the ROI, clipped to it, in the GT frame (metres)."""
    heading = rng.uniform(-0.3, 0.3)
    offset = rng.uniform(-3.0, 3.0)
    half_width = rng.uniform(4.5, 7.0)
    curvature = rng.uniform(-0.004, 0.004)
    along = np.linspace(-45.0, 45.0, 91)
    direction = np.array([np.cos(heading), np.sin(heading)])
    normal = np.array([-np.sin(heading), np.cos(heading)])

    def line_at(lateral: float) -> np.ndarray:
        bend = curvature * along**2
        return (along[:, None] * direction) + ((lateral + offset + bend)[:, None] * normal)

    box = roi_box(config.roi)
    instances: list[MapInstance] = []
    for class_id, lateral in (
        (MapClass.BOUNDARY, half_width),
        (MapClass.DIVIDER, 0.0),
        (MapClass.BOUNDARY, -half_width),
    ):
        clipped = shapely.intersection(shapely.LineString(line_at(lateral)), box)
        instances += [MapInstance(class_id, part) for part in line_parts(clipped)]
    if rng.uniform() < crossing_probability:
        station = rng.uniform(-20.0, 20.0)
        centre = station * direction + (offset + curvature * station**2) * normal
        along_half, across_half = 2.0, half_width
        corners = [(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)]
        ring = np.array(
            [centre + a * along_half * direction + b * across_half * normal for a, b in corners]
        )
        instances.append(MapInstance(MapClass.PED_CROSSING, ring, closed=True))
    return instances


def synthetic_samples(
    num_samples: int,
    seed: int,
    config: GTConfig,
    split: str = "train",
    crossing_probability: float = 0.7,
) -> list[MapSample]:
    """`num_samples` road-scene samples, seeded, ten per scene, 0.5 s apart."""
    rng = np.random.default_rng([seed, num_samples])
    samples = []
    for index in range(num_samples):
        scene = f"road-{seed}-{index // 10:04d}"
        samples.append(
            make_sample(
                sample_id=f"{scene}/{index:06d}",
                dataset="synthetic-roads",
                split=split,
                scene_id=scene,
                location="nowhere",
                timestamp_ns=index * 500_000_000,
                ego2global=np.eye(4),
                lidar2ego=None,
                cameras=[],
                instances=road_scene(rng, config, crossing_probability),
                config=config,
            )
        )
    return samples


def write_synthetic_cache(
    out: Path,
    num_samples: int,
    seed: int,
    config: GTConfig,
    split: str = "train",
    crossing_probability: float = 0.7,
) -> Path:
    """A cache directory of `synthetic_samples` (replaced if it exists)."""
    samples = synthetic_samples(num_samples, seed, config, split, crossing_probability)
    with CacheWriter(out, config, dataset="synthetic-roads", split=split, overwrite=True) as writer:
        for sample in samples:
            writer.add(sample)
    return out


def ablate(
    out: Path,
    steps: int,
    num_train: int,
    num_val: int,
    seed: int,
    batch_size: int,
    threads: int = 1,
    repeats: int = 10,
) -> list[dict[str, Any]]:
    """Train each variant on the same caches and steps, then time them interleaved."""
    config = GTConfig()
    train_dir = write_synthetic_cache(out / "cache-train", num_train, seed, config)
    val_dir = write_synthetic_cache(out / "cache-val", num_val, seed + 1, config, "val")
    rows = []
    for name, switches in VARIANTS.items():
        run = TrainConfig(
            data=str(train_dir),
            val_data=str(val_dir),
            out=str(out / f"run-{name.strip('+').replace('+', '-')}"),
            steps=steps,
            batch_size=batch_size,
            lr=1e-3,
            warmup_steps=min(50, steps // 10),
            seed=seed,
            log_every=max(steps // 10, 1),
            progress=False,
            threads=threads,
            model=replace(SMALL_MODEL, **switches),
            degrade=DegradeConfig(),
        )
        started = time.perf_counter()
        result = train(run)
        val = result.validation[-1]
        rows.append(
            {
                "variant": name,
                "parameters": result.parameters,
                "paper_size_parameters": count_parameters(
                    build_model(replace(ModelConfig(), **switches), config.raster_shape[1:], 3)
                ),
                "mAP_1": val["mAP_1"],
                "mAP_2": val["mAP_2"],
                "first_loss": result.first_loss,
                "final_loss": result.final_loss,
                "train_seconds": time.perf_counter() - started,
            }
        )
        print(f"{name}: trained in {rows[-1]['train_seconds']:.0f} s", file=sys.stderr)
    timings = time_variants(CacheData(train_dir), batch_size, seed, threads, repeats)
    for row in rows:
        row.update(timings[row["variant"]])
    return rows


def time_variants(
    data: CacheData, batch_size: int, seed: int, threads: int, repeats: int
) -> dict[str, dict[str, float]]:
    """Median ms of a training step (forward, loss, backward) and of an inference forward
    (batch of 1), the variants interleaved repeat by repeat so that machine load hits all alike.
    """
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        indices = list(range(min(batch_size, len(data))))
        batch = batch_to_device(data.batch(indices), torch.device("cpu"))
        generator = torch.Generator().manual_seed(seed)
        batch = add_degraded_mask(batch, data.roi, DegradeConfig(), generator)
        single = {k: v[:1] for k, v in batch.items()}
        models = {}
        for name, switches in VARIANTS.items():
            torch.manual_seed(seed)
            models[name] = build_model(replace(SMALL_MODEL, **switches), data.mask_shape, 3)
        metres = (data.roi[2] - data.roi[0], data.roi[3] - data.roi[1])
        samples: dict[str, dict[str, list[float]]] = {
            name: {"train": [], "infer": []} for name in models
        }
        for repeat in range(repeats + 1):  # the first round warms up and is not counted
            for name, model in models.items():
                model.train()
                started = time.perf_counter()
                loss, _ = mapgr_loss(model(batch), batch, LossConfig(), metres)
                loss.backward()
                train_ms = 1000 * (time.perf_counter() - started)
                model.zero_grad(set_to_none=True)
                model.eval()
                started = time.perf_counter()
                with torch.no_grad():
                    model(single)
                infer_ms = 1000 * (time.perf_counter() - started)
                if repeat:
                    samples[name]["train"].append(train_ms)
                    samples[name]["infer"].append(infer_ms)
    finally:
        torch.set_num_threads(previous)
    return {
        name: {
            "train_ms_per_step": statistics.median(times["train"]),
            "inference_ms_per_frame": statistics.median(times["infer"]),
        }
        for name, times in samples.items()
    }


def table(rows: list[dict[str, Any]]) -> str:
    base = rows[0]
    lines = [
        "| variant | parameters | Δ parameters | Δ parameters (paper size) "
        "| train ms/step | Δ | inference ms/frame | Δ | mAP₁ | mAP₂ |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        delta = row["parameters"] - base["parameters"]
        paper_delta = row["paper_size_parameters"] - base["paper_size_parameters"]
        train_ratio = row["train_ms_per_step"] / base["train_ms_per_step"] - 1
        infer_ratio = row["inference_ms_per_frame"] / base["inference_ms_per_frame"] - 1
        lines.append(
            f"| {row['variant']} | {row['parameters']:,} | {delta:+,} | {paper_delta:+,} "
            f"| {row['train_ms_per_step']:.1f} | {train_ratio:+.1%} "
            f"| {row['inference_ms_per_frame']:.1f} | {infer_ratio:+.1%} "
            f"| {row['mAP_1']:.3f} | {row['mAP_2']:.3f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--train", type=int, default=32, help="training samples")
    parser.add_argument("--val", type=int, default=16, help="validation samples")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--repeats", type=int, default=10, help="timing repeats per variant")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = parser.parse_args(argv)
    rows = ablate(
        args.out,
        args.steps,
        args.train,
        args.val,
        args.seed,
        args.batch_size,
        args.threads,
        args.repeats,
    )
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
