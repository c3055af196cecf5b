"""mapdata: training-ready vectorized HD-map ground truth for nuScenes and Argoverse 2.

The core (data model, geometry, sampling, orderings, masks) imports eagerly; the cache reader
and writer, the torch dataset and the evaluator load on first use, so `import mapdata` stays
light.
"""

from __future__ import annotations

import importlib
from typing import Any

from mapdata.permute import permute
from mapdata.raster import rasterize
from mapdata.resample import denormalize, normalize, resample
from mapdata.sample import make_sample
from mapdata.types import (
    CLASS_NAMES,
    PAD_VALUE,
    CameraRecord,
    Discard,
    GTConfig,
    MapClass,
    MapInstance,
    MapSample,
)

__version__ = "0.1.0"

_LAZY = {
    "MapCache": "mapdata.cache.reader",
    "CacheWriter": "mapdata.cache.writer",
    "MapDataset": "mapdata.cache.torch",
    "collate_samples": "mapdata.cache.torch",
    "collate_batch": "mapdata.cache.torch",
    "SampleBatch": "mapdata.cache.batch",
    "SequenceSampler": "mapdata.cache.sequence",
    "evaluate": "mapdata.eval",
    "read_predictions": "mapdata.eval",
    "write_predictions": "mapdata.eval",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mapdata' has no attribute {name!r}")


__all__ = [
    "CLASS_NAMES",
    "PAD_VALUE",
    "CacheWriter",
    "CameraRecord",
    "Discard",
    "GTConfig",
    "MapCache",
    "MapClass",
    "MapDataset",
    "MapInstance",
    "MapSample",
    "SampleBatch",
    "SequenceSampler",
    "__version__",
    "collate_batch",
    "collate_samples",
    "denormalize",
    "evaluate",
    "make_sample",
    "normalize",
    "permute",
    "rasterize",
    "read_predictions",
    "resample",
    "write_predictions",
]
