"""A training run's directory: refusing to clobber an old run, the checkpoint (atomic write,
checked read, the settings a resume must share) and the metrics JSON.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from mapdata.errors import InputError

CHECKPOINT_NAME = "checkpoint.pt"
METRICS_NAME = "metrics.json"
PREDICTIONS_DIR = "predictions"
# What a run writes into its directory; --overwrite removes exactly these.
RUN_FILES = (CHECKPOINT_NAME, METRICS_NAME, PREDICTIONS_DIR)

# What must not change between a run and its resumption (the rest, e.g. --val-every, may).
RESUME_KEYS = (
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
    "ordering",
    "image_scale",
)


def prepare_run_dir(out: Path, resume: bool, overwrite: bool) -> None:
    """Create `out` and check it is a writable folder before any step runs.

    A folder that already holds a run is refused unless `resume` (continue it) or `overwrite`
    (its run files are removed first, so no old predictions stay beside the new run).
    """
    if out.exists() and not out.is_dir():
        raise InputError(out, None, "--out is a file, not a run directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-check-"):
            pass
    except OSError as error:
        raise InputError(out, None, f"--out is not writable ({error.strerror or error})") from None
    existing = [name for name in RUN_FILES if (out / name).exists()]
    if not existing or resume:
        return
    if not overwrite:
        raise InputError(
            out,
            None,
            f"holds a run already ({', '.join(existing)}); pass --resume to continue it or "
            "--overwrite to start a new one there",
        )
    for name in existing:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def save_checkpoint(path: Path, state: Mapping[str, Any]) -> None:
    """torch.save to a temporary file, then an atomic rename over `path`."""
    tmp = path.with_suffix(".tmp")
    torch.save(dict(state), tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, device: torch.device) -> dict[str, Any]:
    """The checkpoint's state; a missing, truncated or foreign file is an InputError naming it."""
    if not path.is_file():
        raise InputError(path, None, "--resume: no checkpoint to resume from")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as error:  # torch raises RuntimeError, EOFError, UnpicklingError, ...
        raise InputError(
            path, None, f"unreadable checkpoint ({type(error).__name__}: {error})"
        ) from None
    keys = ("step", "model", "optimizer", "scheduler", "config")
    missing = [k for k in keys if k not in state] if isinstance(state, dict) else list(keys)
    if missing:
        raise InputError(path, None, f"not a train_mapgr checkpoint (missing {missing})")
    return state


def check_resume(
    path: Path, saved: Mapping[str, Any], current: Mapping[str, Any], fingerprint: str
) -> None:
    """Refuse a resume whose settings (the checkpoint's `config` vs this run's) or training
    cache (`fingerprint`, see `CacheData.fingerprint`) differ from the checkpoint's."""
    config = saved["config"]
    for key in RESUME_KEYS:
        if config.get(key) != current[key]:
            raise InputError(
                path,
                key,
                f"the checkpoint was made with {key} = {config.get(key)}, this run asks for "
                f"{current[key]}; resume with the same settings",
            )
    old = saved.get("data_fingerprint")
    if old is not None and old != fingerprint:
        raise InputError(
            path,
            "data",
            f"the checkpoint was trained on another cache ({config['data']}, fingerprint "
            f"{old}); --data {current['data']} has fingerprint {fingerprint}",
        )


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True))
    os.replace(tmp, path)
