"""GPU readiness check of the MapGR trainer: the paper-size model, AMP, checkpoint/resume.

    PYTHONPATH=. python scripts/gpu_check.py --device cuda --amp [--steps 300] [--json out.json]
    PYTHONPATH=. python scripts/gpu_check.py --device cuda --amp --input cameras

Writes caches of synthetic road scenes, trains the `paper` preset for `--steps` steps in two
halves (the second one resumed from the first one's checkpoint), validates at the end, and
checks: every logged loss and every weight finite, the loss falls (mean of the last tenth of
the logged losses below 0.7 x the first tenth's), the resumed run continues at the saved step
with the optimizer state restored. Reports ms/step, samples/s, peak GPU memory and mAP. Exits 1
when a check fails. `--device cpu --tiny` runs the same sequence on a tiny model, as a test.
`--input cameras`: the paper-size camera model instead (the `paper` preset's ResNet-18-shaped
backbone and ground-plane IPM) on a synthetic nuScenes with rendered cameras at 800 x 450 (the
paper's nuScenes x0.5), converted to mini_train / mini_val caches here.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from mapdata.cli import prepare_nuscenes
from mapdata.mapgr.checkpoint import CHECKPOINT_NAME, METRICS_NAME
from mapdata.mapgr.config import INPUTS
from mapdata.mapgr.presets import PRESETS
from mapdata.mapgr.train import TrainConfig, train
from mapdata.synthetic.camera_render import ImageSettings
from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.synthetic.road_scenes import write_road_cache
from mapdata.types import GTConfig

# A tiny model for `--tiny` (CPU dry runs of this script), and a rate that moves it quickly.
TINY_LR = 3e-3
TINY_CHANGES: dict[str, Any] = {
    "embed_dims": 32,
    "num_queries": 8,
    "num_layers": 3,
    "num_heads": 4,
    "ffn_dims": 64,
    "grl_hidden": 64,
    "grg_embed_dims": 32,
    "encoder_channels": 16,
    "grl_cnn_channels": 16,
}
# The tiny model's camera encoder (on 80 x 45 images).
TINY_CAMERA: dict[str, Any] = {
    "image_channels": (8, 16),
    "image_blocks": 0,
    "image_stem_stride": 1,
    "image_feature_channels": 16,
}


def camera_caches(work: Path, tiny: bool, samples_per_scene: int) -> tuple[Path, Path, Path]:
    """A synthetic nuScenes with rendered cameras (8 scenes: 6 mini_train, 2 mini_val), its two
    caches and its root; 800 x 450 images (80 x 45 with `tiny`)."""
    root = work / "nuscenes"
    images = ImageSettings(scale=0.05 if tiny else 0.5)
    write_nuscenes(root, num_scenes=8, samples_per_scene=samples_per_scene, images=images)
    caches = []
    for split in ("mini_train", "mini_val"):
        cache = work / f"cache-{split}"
        argv = ["--root", str(root), "--version", "v1.0-mini", "--split", split]
        if prepare_nuscenes.main([*argv, "--out", str(cache), "--workers", "1"]) != 0:
            raise RuntimeError(f"prepare_nuscenes {split} failed")
        caches.append(cache)
    return caches[0], caches[1], root


def run_check(args: argparse.Namespace, work: Path) -> tuple[dict[str, Any], list[str]]:
    """Train, resume, validate; the report and the list of failed checks."""
    preset = PRESETS["paper"]
    model = replace(preset.model, **TINY_CHANGES) if args.tiny else preset.model
    camera_root = None
    if args.input == "cameras":
        per_scene = max(2, args.train_frames // 6)
        train_cache, val_cache, root = camera_caches(work, args.tiny, per_scene)
        model = replace(model, input="cameras", **(TINY_CAMERA if args.tiny else {}))
        camera_root = str(root)
    else:
        config_gt = GTConfig(resolution=0.6, num_points=10) if args.tiny else GTConfig()
        train_cache = write_road_cache(work / "train", args.train_frames, 0, config_gt)
        val_cache = write_road_cache(work / "val", args.val_frames, 1, config_gt, split="val")
    config = TrainConfig(
        data=str(train_cache),
        val_data=str(val_cache),
        out=str(work / "run"),
        steps=args.steps,
        batch_size=args.batch_size,
        lr=TINY_LR if args.tiny else preset.lr,
        warmup_steps=min(preset.warmup_steps, args.steps // 10),
        log_every=max(1, args.steps // 50),
        device=args.device,
        threads=1 if args.device == "cpu" else 0,  # a CPU dry run shares its machine
        amp=args.amp,
        progress=not args.quiet,
        stop_at=args.steps // 2,
        image_scale=None,  # the images are rendered at the size the model reads
        camera_root=camera_root,
        model=model,
    )
    if args.device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    started = time.perf_counter()
    first = train(config)
    half = torch.load(work / "run" / CHECKPOINT_NAME, map_location="cpu", weights_only=True)
    second = train(replace(config, stop_at=0), resume=True)
    wall = time.perf_counter() - started
    final = torch.load(work / "run" / CHECKPOINT_NAME, map_location="cpu", weights_only=True)
    metrics = json.loads((work / "run" / METRICS_NAME).read_text())
    losses = [entry["loss"] for entry in metrics["train"]]
    tenth = max(1, len(losses) // 10)
    early, late = sum(losses[:tenth]) / tenth, sum(losses[-tenth:]) / tenth
    seconds = statistics.median([first.seconds_per_step, second.seconds_per_step])
    failures = []
    if not all(math.isfinite(x) for x in losses):
        failures.append("a logged loss is not finite")
    if not all(bool(torch.isfinite(t).all()) for t in final["model"].values()):
        failures.append("a weight is not finite")
    if not late < 0.7 * early:
        failures.append(f"the loss did not fall enough: {early:.4f} -> {late:.4f}")
    if half["step"] != args.steps // 2 or final["step"] != args.steps:
        failures.append(f"checkpoint steps {half['step']}, {final['step']}")
    adam_steps = [float(s["step"]) for s in final["optimizer"]["state"].values()]
    if any(step != args.steps for step in adam_steps):
        failures.append("the optimizer state was not resumed (AdamW step counts differ)")
    validation = second.validation[-1] if second.validation else {}
    if not validation or not math.isfinite(validation["mAP_2"]):
        failures.append("no finite validation mAP")
    report = {
        "device": torch.cuda.get_device_name() if args.device == "cuda" else "cpu",
        "amp": args.amp,
        "input": args.input,
        "steps": args.steps,
        "batch_size": args.batch_size,
        "parameters": second.parameters,
        "ms_per_step": 1000 * seconds,
        "samples_per_second": args.batch_size / seconds,
        "peak_memory_mib": (
            torch.cuda.max_memory_allocated() / 2**20 if args.device == "cuda" else None
        ),
        "loss_first_tenth": early,
        "loss_last_tenth": late,
        "mAP_1": validation.get("mAP_1"),
        "mAP_2": validation.get("mAP_2"),
        "wall_seconds": wall,
        "failures": failures,
    }
    return report, failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("cuda", "cpu"), default="cuda")
    parser.add_argument("--amp", action="store_true", help="bfloat16 autocast (CUDA)")
    parser.add_argument("--steps", type=int, default=300, help="(default: %(default)s)")
    parser.add_argument("--batch-size", type=int, default=4, help="(default: %(default)s)")
    parser.add_argument("--train-frames", type=int, default=64, help="(default: %(default)s)")
    parser.add_argument("--val-frames", type=int, default=16, help="(default: %(default)s)")
    parser.add_argument("--tiny", action="store_true", help="a tiny model (CPU dry run)")
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default="mask",
        help="mask: road scenes through the raster encoder; cameras: the camera model on a "
        "synthetic nuScenes with rendered images (default: %(default)s)",
    )
    parser.add_argument("--json", type=Path, help="also write the report here")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.steps < 2:
        parser.error("--steps must be >= 2 (two halves)")
    if args.device == "cuda" and not torch.cuda.is_available():
        print("gpu_check: no CUDA device is available", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="gpu_check-") as tmp:
        report, failures = run_check(args, Path(tmp))
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)
    verdict = "FAILED: " + "; ".join(failures) if failures else "all checks passed"
    print(
        f"gpu_check: {report['device']}, {report['ms_per_step']:.1f} ms/step, "
        f"{report['samples_per_second']:.1f} samples/s, peak {report['peak_memory_mib']} MiB, "
        f"loss {report['loss_first_tenth']:.3f} -> {report['loss_last_tenth']:.3f}: {verdict}"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
