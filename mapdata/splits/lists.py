"""The published split sets shipped with the package (`lists/<dataset>-<split_set>.json`).

Each file records where its lists come from (repository, commit, paths), the unit it lists
(nuScenes scene names or AV2 log ids), its splits and the scenes / logs the source excludes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from typing import Any

# `official` is the dataset's own split; `geo` is computed from the poses (mapdata.splits.geo);
# the others are published lists.
SPLIT_SETS: tuple[str, ...] = ("official", "streammapnet", "lilja-near", "lilja-far", "geo")
PUBLISHED_SPLIT_SETS: tuple[str, ...] = ("streammapnet", "lilja-near", "lilja-far")


@dataclass(frozen=True)
class PublishedSplits:
    """One published split set of one dataset."""

    dataset: str
    split_set: str
    unit: str
    source: dict[str, Any]
    note: str
    splits: dict[str, tuple[str, ...]]
    excluded: tuple[str, ...]

    def names(self, split: str) -> tuple[str, ...]:
        """The scenes / logs of one split; ValueError listing the split set's splits."""
        if split not in self.splits:
            known = ", ".join(self.splits)
            raise ValueError(
                f"split set {self.split_set!r} of {self.dataset} has no split {split!r}; "
                f"its splits: {known}"
            )
        return self.splits[split]

    def provenance(self) -> str:
        """One line naming the source: repository@commit."""
        return f"{self.source['repository']}@{self.source['commit'][:12]}"


def published_splits(dataset: str, split_set: str) -> PublishedSplits:
    """The shipped lists of a published split set; ValueError when there is none."""
    if split_set not in PUBLISHED_SPLIT_SETS:
        raise ValueError(
            f"{split_set!r} is not a published split set; published: {PUBLISHED_SPLIT_SETS}"
        )
    resource = resources.files("mapdata.splits").joinpath("lists", f"{dataset}-{split_set}.json")
    if not resource.is_file():
        raise ValueError(f"no published {split_set!r} split set for dataset {dataset!r}")
    data = json.loads(resource.read_text())
    return PublishedSplits(
        dataset=data["dataset"],
        split_set=data["split_set"],
        unit=data["unit"],
        source=data["source"],
        note=data["note"],
        splits={name: tuple(names) for name, names in data["splits"].items()},
        excluded=tuple(data["excluded"]),
    )
