"""Which scenes / logs a split of a split set holds, among those present under a root.

One function for the converters and the leakage report, so both take the same scenes:
`official` comes from the dataset (its devkit's lists or its split folders), published sets
from the shipped lists (minus what their source excludes), `geo` from the poses.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

from mapdata.splits.geo import GeoSplitOptions, geo_split
from mapdata.splits.lists import SPLIT_SETS, published_splits
from mapdata.splits.tracks import Track


@dataclass(frozen=True)
class SplitAssignment:
    """Split name -> scenes present under the root (sorted); per split the listed scenes
    that are absent; the present scenes a source excludes (left out of every split)."""

    split_set: str
    splits: dict[str, tuple[str, ...]]
    missing: dict[str, tuple[str, ...]]
    excluded: tuple[str, ...]
    provenance: str
    unit: str = "scenes"  # what the names are: "scenes" (nuScenes) or "logs" (AV2)
    remarks: tuple[str, ...] = ()  # split-set-wide lines for every summary

    def names(self, split: str) -> tuple[str, ...]:
        """The scenes of one split; ValueError naming the split set's splits."""
        if split not in self.splits:
            known = ", ".join(self.splits)
            raise ValueError(
                f"split set {self.split_set!r} has no split {split!r}; its splits: {known}"
            )
        return self.splits[split]

    def notes(self, split: str) -> tuple[str, ...]:
        """Summary lines: listed scenes not found under the root, excluded scenes."""
        notes = list(self.remarks)
        if self.missing.get(split):
            notes.append(
                f"{len(self.missing[split])} listed {self.unit} of {self.split_set}/{split} "
                f"({self.provenance}) are not under the root"
            )
        if self.excluded:
            notes.append(
                f"excluded {len(self.excluded)} {self.unit} the source drops ({self.provenance})"
            )
        return tuple(notes)


def training_split_of(split: str) -> str:
    """The split a split is measured against: `val`/`test` -> `train`, `val_a` -> `train_a`,
    `mini_val` -> `mini_train`."""
    for kind in ("val", "test"):
        if split == kind:
            return "train"
        if split.startswith(f"{kind}_"):
            return "train" + split[len(kind) :]
        if split.endswith(f"_{kind}"):
            return split[: -len(kind)] + "train"
    return "train"


MISSED_RATIO = 0.05  # a geo split this far from a target share is said in the summary


def _missed_ratios(
    tracks: Sequence[Track], splits: Mapping[str, Sequence[str]], ratios: Mapping[str, float]
) -> tuple[str, ...]:
    """One line when some split's share of the samples misses its target by > MISSED_RATIO."""
    samples = {t.scene: t.num_samples for t in tracks}
    total = sum(samples.values()) or 1
    shares = {name: sum(samples[n] for n in names) / total for name, names in splits.items()}
    if all(abs(shares[name] - ratios[name]) <= MISSED_RATIO for name in ratios):
        return ()
    got = ", ".join(f"{name} {shares[name]:.0%}" for name in ratios)
    want = ", ".join(f"{name} {ratios[name]:.0%}" for name in ratios)
    return (
        f"geo split reached {got} of the samples (targets {want}): linked scenes stay together",
    )


def assign_splits(
    split_set: str,
    dataset: str,
    present_scenes: Collection[str],
    official: Mapping[str, Sequence[str]],
    *,
    geo: GeoSplitOptions | None = None,
    tracks: Callable[[], Sequence[Track]] | None = None,
) -> SplitAssignment:
    """The scenes of every split of `split_set`, among `present_scenes` (those under the root).

    `official` is the dataset's own split -> scene names (split set `official`); `tracks`
    gives every present scene's track, read only for `geo` (which needs the poses).
    """
    if split_set not in SPLIT_SETS:
        raise ValueError(f"unknown split set {split_set!r}; expected one of {SPLIT_SETS}")
    present = set(present_scenes)
    if split_set == "official":
        splits = {name: tuple(sorted(set(names) & present)) for name, names in official.items()}
        missing = {name: tuple(sorted(set(names) - present)) for name, names in official.items()}
        return SplitAssignment(split_set, splits, missing, (), f"{dataset} official")
    if split_set == "geo":
        if tracks is None:
            raise ValueError("the geo split set needs the scenes' tracks")
        options = geo or GeoSplitOptions()
        chosen = [t for t in tracks() if t.scene in present]
        computed = geo_split(chosen, options)
        splits = {name: tuple(names) for name, names in computed.items()}
        remarks = _missed_ratios(chosen, splits, options.ratios)
        return SplitAssignment(
            split_set, splits, {}, (), f"geo seed {options.seed}", remarks=remarks
        )
    lists = published_splits(dataset, split_set)
    dropped = set(lists.excluded)
    splits, missing = {}, {}
    for name, names in lists.splits.items():
        wanted = set(names) - dropped
        splits[name] = tuple(sorted(wanted & present))
        missing[name] = tuple(sorted(wanted - present))
    excluded = tuple(sorted(dropped & present))
    unit = "logs" if lists.unit == "log_id" else "scenes"
    return SplitAssignment(split_set, splits, missing, excluded, lists.provenance(), unit)
