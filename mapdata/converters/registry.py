"""Dataset name → converter class, found by scanning the dataset folders of this package.

Each sub-package of `mapdata.converters` (one per dataset) exports its class as `CONVERTER`,
so a new dataset is one new folder: nothing here or in the CLIs changes.
"""

from __future__ import annotations

import importlib
import pkgutil

import mapdata.converters
from mapdata.converters.base import DatasetConverter


def _scan() -> dict[str, type[DatasetConverter]]:
    found: dict[str, type[DatasetConverter]] = {}
    packages = pkgutil.iter_modules(mapdata.converters.__path__)
    for package in sorted(p.name for p in packages if p.ispkg):
        cls = importlib.import_module(f"mapdata.converters.{package}").CONVERTER
        found[cls.name] = cls
    return found


CONVERTERS: dict[str, type[DatasetConverter]] = _scan()


def get_converter(name: str) -> type[DatasetConverter]:
    """The converter class of a dataset; ValueError lists the known names."""
    if name not in CONVERTERS:
        raise ValueError(f"unknown dataset {name!r}; known: {sorted(CONVERTERS)}")
    return CONVERTERS[name]
