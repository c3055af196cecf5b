"""Dataset name → converter class and profile, one folder of this package per dataset.

The dataset names are the sub-packages of `mapdata.converters`, listed without importing
them; `get_converter(name)` imports that dataset's `converter` module only (its `CONVERTER`),
`get_profile(name)` its `profile` module only (its `PROFILE`, no devkit). So a new dataset is
one new folder (nothing here or in the CLIs changes), and a command pays only for the dataset
it was asked for.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mapdata.converters.base import DatasetConverter
    from mapdata.converters.profile import DatasetProfile

_PACKAGE = "mapdata.converters"


@functools.cache
def dataset_names() -> tuple[str, ...]:
    """The known dataset names, sorted (the dataset folders, listed once; nothing imported)."""
    folder = [str(Path(__file__).parent)]
    return tuple(sorted(p.name for p in pkgutil.iter_modules(folder) if p.ispkg))


def _module_of(name: str, module: str) -> object:
    if name not in dataset_names():
        raise ValueError(f"unknown dataset {name!r}; known: {list(dataset_names())}")
    return importlib.import_module(f"{_PACKAGE}.{name}.{module}")


def get_converter(name: str) -> type[DatasetConverter]:
    """The converter class of a dataset; ValueError lists the known names."""
    return _module_of(name, "converter").CONVERTER  # type: ignore[attr-defined,no-any-return]


def find_profile(name: str) -> DatasetProfile | None:
    """The profile of a dataset, or None for a name no folder has (a test's "synthetic")."""
    return get_profile(name) if name in dataset_names() else None


@functools.cache
def get_profile(name: str) -> DatasetProfile:
    """The profile of a dataset (a manifest's `dataset`); ValueError lists the known names."""
    return _module_of(name, "profile").PROFILE  # type: ignore[attr-defined,no-any-return]
