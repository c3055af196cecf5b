"""How often MapTracker's GT association rule agrees with our track ids, frame pair by frame pair.

For every pair of consecutive samples of a scene and every instance of the later one, both
rules say which instance of the earlier frame it continues, or that it has none: ours by equal
`instance_track_id`, MapTracker's by `mapdata.temporal.maptracker.maptracker_links` (its rule
transcribed). A pair agrees when every instance gets the same answer. Disagreements by kind,
with the first examples of each:

    python scripts/compare_maptracker_tracks.py CACHE_DIR [CACHE_DIR ...] [--examples 3]
"""

from __future__ import annotations

import argparse
import itertools
from collections import Counter, defaultdict
from pathlib import Path

from mapdata.cache.reader import MapCache
from mapdata.temporal.maptracker import maptracker_links, our_links
from mapdata.types import ALL_CLASS_NAMES, MapSample

KINDS = {
    "maptracker_links_ours_new": "MapTracker links it, ours opens a new id",
    "ours_links_maptracker_new": "ours keeps an id, MapTracker starts a new track",
    "different_predecessor": "both link it, to different instances",
}


def scenes(cache: MapCache) -> list[list[MapSample]]:
    by_scene: dict[str, list[MapSample]] = defaultdict(list)
    for sample in cache:
        if sample.instance_track_id is None:
            raise SystemExit(f"{cache.path}: {sample.sample_id} has no instance_track_id")
        by_scene[sample.scene_id].append(sample)
    return [
        sorted(s, key=lambda x: (x.timestamp_ns, x.sample_id)) for _, s in sorted(by_scene.items())
    ]


def compare(cache_dir: Path, num_examples: int) -> None:
    cache = MapCache(cache_dir)
    pairs = agreeing_pairs = instances = agreeing = 0
    kinds: Counter[str] = Counter()
    examples: dict[str, list[str]] = defaultdict(list)
    for frames in scenes(cache):
        for prev, curr in itertools.pairwise(frames):
            theirs = maptracker_links(prev, curr, cache.config)
            ours = our_links(prev, curr)
            pairs += 1
            same = theirs == ours
            agreeing_pairs += bool(same.all())
            instances += len(same)
            agreeing += int(same.sum())
            for j in (~same).nonzero()[0].tolist():
                kind = (
                    "maptracker_links_ours_new"
                    if ours[j] < 0
                    else "ours_links_maptracker_new"
                    if theirs[j] < 0
                    else "different_predecessor"
                )
                kinds[kind] += 1
                if len(examples[kind]) < num_examples:
                    name = ALL_CLASS_NAMES[int(curr.instance_class[j])]
                    examples[kind].append(
                        f"{prev.sample_id} -> {curr.sample_id}: {name} {j} (id "
                        f"{int(curr.instance_track_id[j])}): ours {int(ours[j])}, "
                        f"MapTracker {int(theirs[j])}"
                    )
    print(f"{cache_dir} ({cache.manifest['dataset']}, {len(cache)} samples)")
    print(
        f"  frame pairs: {pairs}, in full agreement {agreeing_pairs} "
        f"({100.0 * agreeing_pairs / max(pairs, 1):.1f} %)"
    )
    print(
        f"  instances of the later frame: {instances}, same link {agreeing} "
        f"({100.0 * agreeing / max(instances, 1):.2f} %)"
    )
    for kind, what in KINDS.items():
        print(f"  {what}: {kinds[kind]}")
        for line in examples[kind]:
            print(f"    e.g. {line}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("caches", nargs="+", type=Path, help="caches with track ids")
    parser.add_argument("--examples", type=int, default=3, help="examples per kind (default 3)")
    args = parser.parse_args()
    for cache_dir in args.caches:
        compare(cache_dir, args.examples)


if __name__ == "__main__":
    main()
