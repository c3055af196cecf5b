"""Training loop of the MapGR trainer: AdamW, warm-up + cosine, gradient clipping, exact resume,
periodic validation through the evaluator, a metrics JSON, DDP under torchrun.

Everything random is seeded: the model init by `seed`, the sample order by (seed, epoch), the
mask degradation by (seed, step, rank), dropout by the torch RNG whose state the checkpoint
keeps. On CPU a run and a resumed run give bit-identical weights.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from mapdata.errors import InputError
from mapdata.mapgr.bev import DEGRADED_MASK_KEY
from mapdata.mapgr.config import LossConfig, ModelConfig
from mapdata.mapgr.data import CacheData
from mapdata.mapgr.degrade import DegradeConfig, degrade_masks
from mapdata.mapgr.losses import mapgr_loss
from mapdata.mapgr.model import MapGR, MapGROutput, build_model, count_parameters
from mapdata.mapgr.predict import SamplePrediction, decode_predictions
from mapdata.mapgr.sampler import StepSampler
from mapdata.mapgr.schedule import WarmupCosine
from mapdata.mapgr.validate import evaluate_predictions, save_predictions

CHECKPOINT_NAME = "checkpoint.pt"
METRICS_NAME = "metrics.json"
# Seed-stream tags of the degradation generator (training steps vs validation batches).
_TRAIN_STREAM, _VAL_STREAM = 0, 1


@dataclass(frozen=True)
class TrainConfig:
    """One training run; `model`, `loss` and `degrade` travel into the checkpoint."""

    data: str
    out: str
    val_data: str | None = None
    val_interval: int = 1
    steps: int = 1000
    batch_size: int = 4
    lr: float = 6e-4
    weight_decay: float = 0.01
    warmup_steps: int = 50
    min_lr_ratio: float = 1e-3
    grad_clip: float = 35.0
    seed: int = 0
    val_every: int = 0
    checkpoint_every: int = 0
    log_every: int = 10
    device: str = "cpu"
    threads: int = 0
    amp: bool = False
    stop_at: int = 0
    max_predictions: int = 50
    progress: bool = True
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    degrade: DegradeConfig = field(default_factory=DegradeConfig)

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["model"] = self.model.to_dict()
        return data


class TrainingFailed(RuntimeError):
    """Training could not go on (a non-finite loss); the last checkpoint is kept."""


@dataclass
class TrainResult:
    """What a finished run reports (also in RUN_DIR/metrics.json)."""

    steps: int
    final_loss: float
    first_loss: float | None
    seconds_per_step: float
    parameters: int
    validation: list[dict[str, Any]]


@dataclass(frozen=True)
class _Distributed:
    rank: int
    world_size: int
    local_rank: int

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: str) -> _Distributed:
    """Join the torchrun process group when WORLD_SIZE > 1 (gloo on CPU, nccl on CUDA)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return _Distributed(0, 1, 0)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device == "cuda" else "gloo")
    return _Distributed(dist.get_rank(), world_size, int(os.environ.get("LOCAL_RANK", "0")))


def _device(config: TrainConfig, context: _Distributed) -> torch.device:
    if config.device == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: no CUDA device is available")
        torch.cuda.set_device(context.local_rank)
        return torch.device("cuda", context.local_rank)
    if config.device != "cpu":
        raise ValueError(f"device must be cpu or cuda, got {config.device!r}")
    return torch.device("cpu")


def batch_to_device(batch: Mapping[str, Any], device: torch.device) -> dict[str, Any]:
    """Tensors of a collated batch on `device`; the uint8 mask becomes float32 there (it is
    copied as uint8, a quarter of the bytes)."""
    moved = {
        key: value.to(device, non_blocking=True) if isinstance(value, torch.Tensor) else value
        for key, value in batch.items()
    }
    if "mask" in moved:
        moved["mask"] = moved["mask"].float()
    return moved


def _generator(seed: int, stream: int, index: int, rank: int) -> torch.Generator:
    state = np.random.SeedSequence([seed, stream, index, rank]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def add_degraded_mask(
    batch: dict[str, Any],
    roi: tuple[float, float, float, float],
    config: DegradeConfig,
    generator: torch.Generator,
) -> dict[str, Any]:
    """The raster encoder's input: a degraded copy of the batch's cached mask."""
    degraded = degrade_masks(
        batch["mask"], batch["classes"], batch["points"], roi, config, generator
    )
    return {**batch, DEGRADED_MASK_KEY: degraded}


def _metres_per_unit(roi: tuple[float, float, float, float]) -> tuple[float, float]:
    return (roi[2] - roi[0], roi[3] - roi[1])


@torch.no_grad()
def predict_dataset(
    model: MapGR,
    data: CacheData,
    config: TrainConfig,
    device: torch.device,
) -> list[SamplePrediction]:
    """Predictions for every sample of `data`, in order, on a fixed degradation."""
    was_training = model.training
    model.eval()
    predictions: list[SamplePrediction] = []
    for start in range(0, len(data), config.batch_size):
        indices = list(range(start, min(start + config.batch_size, len(data))))
        batch = batch_to_device(data.batch(indices), device)
        generator = _generator(config.seed, _VAL_STREAM, start, 0)
        batch = add_degraded_mask(batch, data.roi, config.degrade, generator)
        with _autocast(config, device):
            output = model(batch)
        predictions += decode_predictions(
            output, batch["sample_id"], data.roi, config.max_predictions
        )
    model.train(was_training)
    return predictions


def _autocast(config: TrainConfig, device: torch.device) -> torch.autocast:
    return torch.autocast(
        device_type=device.type, dtype=torch.bfloat16, enabled=config.amp and device.type == "cuda"
    )


# What must not change between a run and its resumption (the rest, e.g. --val-every, may).
_RESUME_KEYS = (
    "steps",
    "batch_size",
    "lr",
    "weight_decay",
    "warmup_steps",
    "min_lr_ratio",
    "grad_clip",
    "seed",
    "model",
    "loss",
    "degrade",
)


def _check_resume(saved: dict[str, Any], config: TrainConfig) -> None:
    current = json.loads(json.dumps(config.to_dict()))
    for key in _RESUME_KEYS:
        if saved[key] != current[key]:
            raise InputError(
                Path(config.out) / CHECKPOINT_NAME,
                key,
                f"the checkpoint was made with {key} = {saved[key]}, this run asks for "
                f"{current[key]}; resume with the same settings",
            )


def _save_checkpoint(
    path: Path,
    step: int,
    model: MapGR,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    config: TrainConfig,
) -> None:
    state = {
        "step": step,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "sampler": {"seed": config.seed, "position": step},
        "config": json.loads(json.dumps(config.to_dict())),
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)


def train(config: TrainConfig, resume: bool = False) -> TrainResult:
    """Run (or, with resume, continue) a training run; writes into config.out.

    `config.threads` > 0 sets torch's CPU threads for the run (1 is much faster than 2 on a
    loaded machine); the thread count and the deterministic-algorithms flag are restored after.
    """
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    try:
        if config.threads > 0:
            torch.set_num_threads(config.threads)
        return _train(config, resume)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def _train(config: TrainConfig, resume: bool) -> TrainResult:
    context = _init_distributed(config.device)
    device = _device(config, context)
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    train_data = CacheData(config.data)
    # The model predicts as many points and classes as the cache holds per instance.
    model = replace(
        config.model,
        num_points=train_data.num_points,
        num_classes=len(train_data.config.classes),
    )
    config = replace(config, model=model)
    val_data = CacheData(config.val_data, config.val_interval) if config.val_data else None
    if val_data is not None and val_data.config.config_hash != train_data.config.config_hash:
        raise InputError(config.val_data, None, "validation cache has another GT config")

    torch.manual_seed(config.seed)
    model = build_model(config.model, train_data.mask_shape, train_data.mask_channels).to(device)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=config.lr, weight_decay=config.weight_decay, foreach=True
    )
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, WarmupCosine(config.steps, config.warmup_steps, config.min_lr_ratio)
    )
    metrics: dict[str, Any] = {"train": [], "val": []}
    start_step = 0
    if resume:
        start_step, metrics = _restore(out, model, optimizer, scheduler, config, device)
    inner = model
    if context.world_size > 1:
        model = nn.parallel.DistributedDataParallel(
            model, device_ids=[context.local_rank] if device.type == "cuda" else None
        )
    parameters = count_parameters(inner)
    metrics.update(config=config.to_dict(), parameters=parameters, world_size=context.world_size)

    sampler = StepSampler(
        len(train_data), config.batch_size, config.seed, context.rank, context.world_size
    )
    metres = _metres_per_unit(train_data.roi)
    end_step = config.stop_at if 0 < config.stop_at < config.steps else config.steps
    step_seconds: list[float] = []
    last_loss = float("nan")
    model.train()
    bar = tqdm(
        range(start_step, end_step),
        desc="train_mapgr",
        disable=not (config.progress and context.is_main),
        initial=start_step,
        total=config.steps,
    )
    for step in bar:
        started = time.perf_counter()
        batch = batch_to_device(train_data.batch(sampler.indices(step)), device)
        generator = _generator(config.seed, _TRAIN_STREAM, step, context.rank)
        batch = add_degraded_mask(batch, train_data.roi, config.degrade, generator)
        with _autocast(config, device):
            output = model(batch)
        _check_finite(output, step)
        loss, parts = mapgr_loss(output, batch, config.loss, metres)
        if not math.isfinite(parts["total"]):
            raise TrainingFailed(f"step {step}: the loss is {parts['total']} ({parts})")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        scheduler.step()
        step_seconds.append(time.perf_counter() - started)
        last_loss = parts["total"]
        done = step + 1
        if context.is_main and (step % config.log_every == 0 or done == config.steps):
            entry = {"step": step, "loss": last_loss, "lr": scheduler.get_last_lr()[0]}
            metrics["train"].append({**entry, "grad_norm": float(grad_norm), "parts": parts})
            bar.set_postfix(loss=f"{last_loss:.4f}")
        if val_data is not None and _due(done, config.val_every, config.steps):
            if context.is_main:
                metrics["val"].append(_validate(inner, val_data, config, device, out, done))
            _barrier(context)
        every = config.checkpoint_every or config.val_every
        if _due(done, every, config.steps) or done == end_step:
            if context.is_main:
                _save_checkpoint(out / CHECKPOINT_NAME, done, inner, optimizer, scheduler, config)
                _write_json(out / METRICS_NAME, metrics)
            _barrier(context)
    bar.close()
    seconds = statistics.median(step_seconds) if step_seconds else float("nan")
    metrics["seconds_per_step"] = seconds
    if context.is_main:
        _write_json(out / METRICS_NAME, metrics)
    first = metrics["train"][0]["loss"] if metrics["train"] else None
    return TrainResult(end_step, last_loss, first, seconds, parameters, metrics["val"])


def _restore(
    out: Path,
    model: MapGR,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    config: TrainConfig,
    device: torch.device,
) -> tuple[int, dict[str, Any]]:
    """Load OUT/checkpoint.pt into the run; its step and the metrics logged up to it."""
    path = out / CHECKPOINT_NAME
    if not path.is_file():
        raise InputError(path, None, "--resume: no checkpoint to resume from")
    saved = torch.load(path, map_location=device, weights_only=True)
    _check_resume(saved["config"], config)
    model.load_state_dict(saved["model"])
    optimizer.load_state_dict(saved["optimizer"])
    scheduler.load_state_dict(saved["scheduler"])
    torch.set_rng_state(saved["torch_rng"])
    if saved["cuda_rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(saved["cuda_rng"])
    step = int(saved["step"])
    metrics: dict[str, Any] = {"train": [], "val": []}
    if (out / METRICS_NAME).is_file():
        previous = json.loads((out / METRICS_NAME).read_text())
        metrics["train"] = [e for e in previous["train"] if e["step"] < step]
        metrics["val"] = [e for e in previous["val"] if e["step"] <= step]
    return step, metrics


def _check_finite(output: MapGROutput, step: int) -> None:
    """Stop on NaN/inf predictions before they reach the matcher."""
    for layer, (logits, points) in enumerate(zip(output.class_logits, output.points, strict=True)):
        if not (bool(torch.isfinite(logits).all()) and bool(torch.isfinite(points).all())):
            raise TrainingFailed(f"step {step}: layer {layer} predicts non-finite values")


def _due(done: int, every: int, total: int) -> bool:
    return done == total or (every > 0 and done % every == 0)


def _barrier(context: _Distributed) -> None:
    if context.world_size > 1:
        dist.barrier()


def _validate(
    model: MapGR,
    data: CacheData,
    config: TrainConfig,
    device: torch.device,
    out: Path,
    step: int,
) -> dict[str, Any]:
    predictions = predict_dataset(model, data, config, device)
    path = out / "predictions" / f"step_{step:07d}.parquet"
    frames = save_predictions(predictions, path)
    result = evaluate_predictions(data.eval_gt(), frames, str(path), data.config.classes)
    return {"step": step, "predictions": str(path.relative_to(out)), **result}
