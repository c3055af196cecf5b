"""The split-set options shared by `prepare_*` and `mapdata splits`: parsing and the
source options they add to a cache's identity."""

from __future__ import annotations

import argparse
import math

from mapdata.splits.geo import GeoSplitOptions
from mapdata.splits.lists import SPLIT_SETS


def parse_ratios(text: str) -> dict[str, float]:
    """`train=0.8,val=0.2` -> {"train": 0.8, "val": 0.2} (order kept)."""
    ratios: dict[str, float] = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        try:
            ratios[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise argparse.ArgumentTypeError(f"bad --geo-ratios {text!r}: want train=0.8,val=0.2")
    return ratios


def add_split_set_options(parser: argparse.ArgumentParser) -> None:
    """--split-set and the geo split's knobs."""
    parser.add_argument(
        "--split-set",
        choices=SPLIT_SETS,
        default="official",
        help="which scenes/logs form the splits: the dataset's own (official), StreamMapNet's, "
        "Lilja et al.'s near/far extrapolation lists, or geo (disjoint, computed from the "
        "poses) (default: %(default)s)",
    )
    parser.add_argument(
        "--geo-ratios",
        type=parse_ratios,
        default={"train": 0.8, "val": 0.2},
        metavar="R",
        help="geo: share of each city's samples per split (default: train=0.8,val=0.2)",
    )
    parser.add_argument(
        "--geo-distance",
        type=float,
        default=None,
        metavar="M",
        help="geo: scenes whose samples come this close are kept together (default: the ROI's "
        "full diagonal, so no patch of one split overlaps a patch of another)",
    )
    parser.add_argument(
        "--geo-seed", type=int, default=0, help="geo: seed of the tie-breaks (default: 0)"
    )
    parser.add_argument(
        "--nearest-train",
        action="store_true",
        help="record per sample its distance to the nearest sample of the split set's "
        "training split (column nearest_train_m; reads that split's poses) (default: off)",
    )


def geo_options(
    args: argparse.Namespace, roi: tuple[float, float, float, float]
) -> GeoSplitOptions:
    """The geo split's options (ValueError when bad); the default distance is the ROI's full
    diagonal."""
    x_min, y_min, x_max, y_max = roi
    distance = args.geo_distance
    if distance is None:
        distance = 2 * math.hypot(max(-x_min, x_max), max(-y_min, y_max))
    return GeoSplitOptions(ratios=dict(args.geo_ratios), distance=distance, seed=args.geo_seed)


def split_set_source_options(
    split_set: str, geo: GeoSplitOptions, nearest_train: bool = False
) -> dict[str, str | float | int | bool]:
    """What a split set adds to the cache's identity (nothing for `official` without
    --nearest-train, so caches written before split sets existed keep theirs)."""
    options: dict[str, str | float | int | bool] = {"nearest_train": True} if nearest_train else {}
    if split_set == "official":
        return options
    options["split_set"] = split_set
    if split_set == "geo":
        options["geo_ratios"] = ",".join(f"{k}={v:g}" for k, v in geo.ratios.items())
        options["geo_distance"] = geo.distance
        options["geo_seed"] = geo.seed
    return options
