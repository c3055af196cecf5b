"""Which scenes / logs go to which split: published split sets, a geographically disjoint
split computed from the ego poses, and a report of how much a split leaks.

Dataset-agnostic: everything here works on `Track`s (a scene's sample positions in its city's
frame); reading the poses of a dataset lives in that dataset's converter folder.
"""

from mapdata.splits.geo import GeoSplitOptions, geo_split, linked_groups
from mapdata.splits.leakage import SplitLeakage, split_leakage
from mapdata.splits.lists import SPLIT_SETS, PublishedSplits, published_splits
from mapdata.splits.tracks import Track

__all__ = [
    "SPLIT_SETS",
    "GeoSplitOptions",
    "PublishedSplits",
    "SplitLeakage",
    "Track",
    "geo_split",
    "linked_groups",
    "published_splits",
    "split_leakage",
]
