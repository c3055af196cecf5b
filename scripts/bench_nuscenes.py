"""Benchmark: nuScenes GT per worker on a city-scale synthetic map, indexed path vs reference.

Writes a synthetic nuScenes dataset (one city-sized map, `--scale 9`: > 5,000 divider lines,
> 3,000 polygons) unless `--root` names one, then in one process and one run times
  * indexed: `NuScenesConverter.convert_task` (the task's table records, GT via the STRtree index,
    fixed-number sampling and masks: the whole per-sample path of `prepare_nuscenes`), and
  * reference: the literal per-record loops of tests/reference/nuscenes.py plus the same
    `make_sample`, on a subset of the same samples,
and prints samples/s per worker (median over repeats, CPU time of this process, and wall
time) and the ratio. The indexed path is also timed with the track ids switched off (the GT
alone, what the reference computes) and the track ids alone, on the same samples.
`--centerlines` writes the map with lane connectors and converts the four classes (the
reference adds its literal rule 4, devkit + networkx, per sample).
Run: `PYTHONPATH=. OMP_NUM_THREADS=1 python scripts/bench_nuscenes.py [--centerlines]`.
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

from benchlib import bench_parser, medians, parse_args, run
from nuscenes.map_expansion.map_api import NuScenesMap

from mapdata.converters.nuscenes import NuScenesConverter, scene
from mapdata.converters.nuscenes.maps import load_map_index
from mapdata.converters.track_ids import planar_world_lines, with_track_ids
from mapdata.sample import make_sample
from mapdata.synthetic.nuscenes import write_nuscenes
from mapdata.types import ALL_CLASS_NAMES, CLASS_NAMES, GTConfig, MapClass, MapInstance, MapSample

VERSION = "v1.0-mini"
LOCATION = "boston-seaport"


QUICK_ARGS = ("--scenes", "2", "--repeats", "3")


def rates(count_samples: Callable[[], int], repeats: int) -> tuple[float, float, int]:
    """Samples/s over the median CPU and the median wall time of `repeats` runs, and the
    samples per run."""
    timing = medians(count_samples, repeats)
    return timing.result / timing.cpu, timing.result / timing.wall, timing.result


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--root", type=Path, default=None, help="existing synthetic dataroot")
    parser.add_argument("--scale", type=float, default=9.0)
    parser.add_argument("--scenes", type=int, default=10, help="scenes of 40 samples")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-samples", type=int, default=10)
    parser.add_argument("--origin", choices=["lidar", "ego"], default="lidar")
    parser.add_argument(
        "--centerlines",
        action="store_true",
        help="four classes, on a map with lane connectors (default: off, the three classes)",
    )
    args = parse_args(parser, argv, QUICK_ARGS)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from tests.reference.nuscenes import reference_centerlines, reference_instances

    with tempfile.TemporaryDirectory() as scratch:
        root = args.root or Path(scratch)
        if args.root is None:
            start = time.perf_counter()
            info = write_nuscenes(
                root,
                version=VERSION,
                locations=(LOCATION,),
                num_scenes=args.scenes,
                samples_per_scene=40,
                scale=args.scale,
                mask_resolution=None,
                placeholder_files=False,
                lane_connectors=args.centerlines,
            )
            counts = info.map_records[LOCATION]
            print(
                f"wrote city map in {time.perf_counter() - start:.1f} s: "
                f"{counts['road_divider'] + counts['lane_divider']} dividers, "
                f"{counts['line']} lines, {counts['polygon']} polygons "
                f"({counts['ped_crossing']} crossings, {counts['road_segment']} road segments, "
                f"{counts['lane']} lanes, {counts['lane_connector']} lane connectors), "
                f"{info.num_samples} samples"
            )
        classes = ALL_CLASS_NAMES if args.centerlines else CLASS_NAMES
        config = GTConfig(origin=args.origin, classes=classes)
        converters = [
            NuScenesConverter(root, VERSION, s, config) for s in ("mini_train", "mini_val")
        ]
        start = time.perf_counter()
        jobs = [(c, task) for c in converters for task in c.list_tasks().tasks]
        print(f"tables read in {time.perf_counter() - start:.1f} s (once per split, driver)")
        start = time.perf_counter()
        load_map_index(str(root), LOCATION, config.has_centerline)
        print(f"map index built in {time.perf_counter() - start:.1f} s (once per worker)")

        def indexed() -> int:
            return sum(len(c.convert_task(task, frozenset())) for c, task in jobs)

        cpu, wall, count = rates(indexed, args.repeats)
        print(f"indexed:   {cpu:8.1f} samples/s CPU, {wall:8.1f} wall ({count} samples/run)")
        with mock.patch.object(scene, "with_track_ids", lambda results, _lines: list(results)):
            gt_cpu, gt_wall, _ = rates(indexed, args.repeats)
        print(f"  GT alone (track ids off): {gt_cpu:8.1f} samples/s CPU, {gt_wall:8.1f} wall")
        converted = [c.convert_task(task, frozenset()) for c, task in jobs]
        lines = planar_world_lines(config.origin)

        def track_ids() -> int:
            return sum(len(with_track_ids(results, lines)) for results in converted)

        ids_cpu, ids_wall, _ = rates(track_ids, args.repeats)
        print(f"  track ids alone:          {ids_cpu:8.1f} samples/s CPU, {ids_wall:8.1f} wall")

        samples = [
            r for r in jobs[0][0].convert_task(jobs[0][1], frozenset()) if isinstance(r, MapSample)
        ]
        step = max(1, len(samples) // args.reference_samples)
        subset = samples[::step][: args.reference_samples]
        nmap = NuScenesMap(dataroot=str(root), map_name=LOCATION)

        def reference() -> int:
            for sample in subset:
                found = reference_instances(
                    nmap, sample.ego2global, sample.lidar2ego, config.roi, config.origin
                )
                instances = [
                    MapInstance(MapClass(c), line, bool((line[0] == line[-1]).all()))
                    for c, lines in found.items()
                    for line in lines
                ]
                if config.has_centerline:
                    lanes = reference_centerlines(
                        nmap, sample.ego2global, sample.lidar2ego, config.roi, config.origin
                    )
                    instances += [MapInstance(MapClass.CENTERLINE, line, False) for line in lanes]
                make_sample(
                    sample_id=sample.sample_id,
                    dataset="nuscenes",
                    split="bench",
                    scene_id=sample.scene_id,
                    location=LOCATION,
                    timestamp_ns=sample.timestamp_ns,
                    ego2global=sample.ego2global,
                    lidar2ego=sample.lidar2ego,
                    cameras=sample.cameras,
                    instances=instances,
                    config=config,
                )
            return len(subset)

        ref_cpu, ref_wall, ref_count = rates(reference, args.repeats)
        print(
            f"reference: {ref_cpu:8.1f} samples/s CPU, {ref_wall:8.1f} wall "
            f"({ref_count} samples/run)"
        )
        print(f"speed-up:  {cpu / ref_cpu:8.1f}x CPU, {wall / ref_wall:8.1f}x wall")
    return 0


if __name__ == "__main__":
    run(main)
