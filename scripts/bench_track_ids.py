"""Benchmark: track ids of whole scenes (`scene_track_ids`) against the old algorithm, one run.

    PYTHONPATH=. OMP_NUM_THREADS=1 python scripts/bench_track_ids.py [--scale 3] [--scenes 10]
        [--av2-root ../shared/fixtures/av2/sensor/val] [--rounds 5] [--quick]

Inputs, converted once before timing: a synthetic nuScenes city (`--scale`, `--scenes` of 40
samples, the converter's `convert_task`) and, when `--av2-root` exists, the AV2 logs there
(frames from the poses at 10 Hz). Each round times, back to back and alternating which goes
first, `mapdata.converters.track_ids.scene_track_ids` and the literal copy of the old algorithm
(`tests/reference/track_ids.py`) over every scene; the figures are medians over the rounds of
this process's CPU time per sample (one thread). The ids of both must be equal (exit 1 if not).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one worker = one thread, before numpy loads

import statistics
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from benchlib import bench_parser, parse_args, run

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from mapdata.converters.av2 import Av2Converter  # noqa: E402
from mapdata.converters.nuscenes import NuScenesConverter  # noqa: E402
from mapdata.converters.track_ids import (  # noqa: E402
    WorldLines,
    planar_world_lines,
    scene_track_ids,
    se3_world_lines,
)
from mapdata.synthetic.nuscenes import write_nuscenes  # noqa: E402
from mapdata.types import CLASS_NAMES, GTConfig, MapSample  # noqa: E402
from tests.reference.track_ids import (  # noqa: E402
    Lines,
    lines_of,
    reference_scene_track_ids,
    reference_se3_world_lines,
)

QUICK_ARGS = ("--rounds", "3", "--scenes", "4")
DEFAULT_AV2 = REPO_ROOT.parent / "shared" / "fixtures" / "av2" / "sensor" / "val"
Scenes = list[list[MapSample]]
Assign = Callable[..., list[np.ndarray]]  # the new or the old algorithm, each with its world lines


def scenes_of(results: Sequence[object]) -> Scenes:
    """Samples grouped by scene, each scene in time order (as the converters pass them)."""
    by_scene: dict[str, list[MapSample]] = defaultdict(list)
    for r in results:
        if isinstance(r, MapSample):
            by_scene[r.scene_id].append(r)
    return [
        sorted(s, key=lambda r: (r.timestamp_ns, r.sample_id)) for _, s in sorted(by_scene.items())
    ]


def nuscenes_scenes(root: Path, scale: float, num_scenes: int, config: GTConfig) -> Scenes:
    write_nuscenes(
        root,
        version="v1.0-mini",
        locations=("singapore-onenorth",),
        num_scenes=num_scenes,
        samples_per_scene=40,
        scale=scale,
        mask_resolution=None,
        placeholder_files=False,
    )
    results = []
    for split in ("mini_train", "mini_val"):
        converter = NuScenesConverter(root, "v1.0-mini", split, config)
        for task in converter.list_tasks().tasks:
            results += converter.convert_task(task, frozenset())
    return scenes_of(results)


def av2_scenes(root: Path, config: GTConfig) -> Scenes:
    converter = Av2Converter(root.parent, root.name, config, frames="poses", hz=10.0)
    results = []
    for task in converter.list_tasks().tasks:
        results += converter.convert_task(task, frozenset())
    return scenes_of(results)


def all_ids(assign: Assign, world_lines: WorldLines | Lines, scenes: Scenes) -> list[list[int]]:
    return [ids.tolist() for scene in scenes for ids in assign(scene, world_lines)]


def compare(name: str, scenes: Scenes, world_lines: tuple[Lines, WorldLines], rounds: int) -> bool:
    """Print old and new ms/sample (medians of CPU time) and whether the ids are equal;
    `world_lines`: the old and the new way to move a sample's lines into the world."""
    samples = sum(len(s) for s in scenes)
    instances = sum(len(r.instance_class) for s in scenes for r in s)
    paths = {
        "old": (reference_scene_track_ids, world_lines[0]),
        "new": (scene_track_ids, world_lines[1]),
    }
    times: dict[str, list[float]] = {k: [] for k in paths}
    for round_ in range(rounds):
        order = list(paths) if round_ % 2 == 0 else list(paths)[::-1]
        for key in order:
            start = time.process_time()
            all_ids(*paths[key], scenes)
            times[key].append(time.process_time() - start)
    same = all_ids(*paths["old"], scenes) == all_ids(*paths["new"], scenes)
    old, new = (statistics.median(times[k]) * 1e3 / samples for k in ("old", "new"))
    print(
        f"{name}: {len(scenes)} scenes, {samples} samples, {instances} instances: "
        f"old {old:.3f} ms/sample, new {new:.3f} ms/sample ({old / new:.2f}x), "
        f"ids {'equal' if same else 'DIFFER'}"
    )
    return same


def main(argv: list[str]) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--scale", type=float, default=3.0, help="synthetic city scale")
    parser.add_argument("--scenes", type=int, default=10, help="nuScenes scenes of 40 samples")
    parser.add_argument("--av2-root", type=Path, default=DEFAULT_AV2, help="AV2 split folder")
    parser.add_argument("--rounds", type=int, default=5)
    args = parse_args(parser, argv, QUICK_ARGS)
    if args.rounds < 1 or args.scenes < 1:
        parser.error("--rounds and --scenes must be >= 1")
    config = GTConfig(origin="lidar", classes=CLASS_NAMES)
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    ok = True
    with tempfile.TemporaryDirectory() as scratch:
        scenes = nuscenes_scenes(Path(scratch), args.scale, args.scenes, config)
        planar = planar_world_lines(config.origin)
        ok &= compare("nuscenes", scenes, (lines_of(planar), planar), args.rounds)
    if args.av2_root.is_dir():
        av2_config = GTConfig(origin="ego", classes=CLASS_NAMES)  # AV2 GT is in the ego frame
        scenes = av2_scenes(args.av2_root, av2_config)
        ok &= compare("av2", scenes, (reference_se3_world_lines, se3_world_lines), args.rounds)
    else:
        print(f"av2: skipped, no logs at {args.av2_root}")
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0 if ok else 1


if __name__ == "__main__":
    run(main)
