"""mapdata: training-ready vectorized HD-map ground truth for nuScenes and Argoverse 2.

`permute` and `resample` import eagerly (numpy and shapely); every other public name (the data
model, sampling, masks, the cache reader and writer, the torch dataset, the evaluator) loads on
first use, so `import mapdata` (and with it every `mapdata.<sub>` import and every command's
`--help`) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

# `permute` and `resample` name both a function and its module: imported here, so that the
# function wins over the submodule the import system would bind to the same attribute later.
from mapdata.permute import permute
from mapdata.resample import resample

__version__ = "0.1.0"

# name -> the module that defines it, imported on first access (module __getattr__).
_LAZY = {
    "CLASS_NAMES": "mapdata.types",
    "PAD_VALUE": "mapdata.types",
    "CameraRecord": "mapdata.types",
    "Discard": "mapdata.types",
    "GTConfig": "mapdata.types",
    "MapClass": "mapdata.types",
    "MapInstance": "mapdata.types",
    "MapSample": "mapdata.types",
    "rasterize": "mapdata.raster",
    "denormalize": "mapdata.resample",
    "normalize": "mapdata.resample",
    "make_sample": "mapdata.sample",
    "MapCache": "mapdata.cache.reader",
    "CacheWriter": "mapdata.cache.writer",
    "MapDataset": "mapdata.cache.torch",
    "collate_samples": "mapdata.cache.torch",
    "collate_batch": "mapdata.cache.torch",
    "SampleBatch": "mapdata.cache.batch",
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
