"""Benchmark the AV2 converter against the literal reference, on one worker, in one run.

    PYTHONPATH=. python scripts/bench_av2.py [--root ../shared/fixtures/av2/sensor/val]
        [--rounds 5] [--reference-stride 4] [--json OUT] [--quick]

Frames come from the logs' poses at 10 Hz (the fixtures have no sensor files). Three timings,
each the median over interleaved rounds of CPU seconds of this process (one thread, so other
load on a shared machine disturbs it less than wall time; wall time is printed beside it):
- `fast GT`: index each log's map, then all its frames' instances (`log_instances`);
- `fast sample`: the same plus the core's `make_sample` (resample + rasterize), i.e. a whole
  `convert_log` minus file reading;
- `reference`: `tests/reference/av2.py` on every `--reference-stride`-th frame (it is slow).
The speed-up is fast GT over reference, frames/s against frames/s, the median of the rounds'
ratios (each round times both paths back to back).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one worker = one thread, before numpy loads

import json
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from benchlib import bench_parser, parse_args, run, timed

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from mapdata.converters.av2.frames import pose_frames, read_poses  # noqa: E402
from mapdata.converters.av2.gt import log_instances  # noqa: E402
from mapdata.converters.av2.index import LogIndex  # noqa: E402
from mapdata.converters.av2.log_map import LogMap, load_log_map  # noqa: E402
from mapdata.sample import make_sample  # noqa: E402
from mapdata.types import GTConfig  # noqa: E402
from tests.reference.av2 import reference_instances  # noqa: E402

Log = tuple[LogMap, list[np.ndarray]]
QUICK_ARGS = ("--rounds", "3")


def load_logs(root: Path, hz: float) -> list[Log]:
    logs = []
    for log_dir in sorted(p for p in root.iterdir() if (p / "map").is_dir()):
        poses = read_poses(log_dir)
        frames, _ = pose_frames(log_dir.name, poses, hz)
        logs.append((load_log_map(log_dir), [poses.matrices[f.pose_index] for f in frames]))
    return logs


def fast_gt(logs: list[Log], config: GTConfig) -> int:
    count = 0
    for log_map, poses in logs:
        count += len(log_instances(LogIndex(log_map), np.array(poses), config))
    return count


def fast_sample(logs: list[Log], config: GTConfig) -> int:
    count = 0
    for log_map, poses in logs:
        frames = log_instances(LogIndex(log_map), np.array(poses), config)
        for pose, instances in zip(poses, frames, strict=True):
            make_sample(
                sample_id=f"{log_map.log_id}/{count}",
                dataset="av2",
                split="val",
                scene_id=log_map.log_id,
                location=log_map.city,
                timestamp_ns=count,
                ego2global=pose,
                lidar2ego=None,
                cameras=[],
                instances=instances,
                config=config,
            )
            count += 1
    return count


def reference(logs: list[Log], config: GTConfig, stride: int) -> int:
    count = 0
    for log_map, poses in logs:
        for pose in poses[::stride]:
            reference_instances(log_map, pose, config.roi)
            count += 1
    return count


def summarize(frames: int, cpu: list[float], wall: list[float]) -> dict[str, float]:
    cpu_s, wall_s = statistics.median(cpu), statistics.median(wall)
    return {
        "frames": frames,
        "cpu_s": cpu_s,
        "wall_s": wall_s,
        "fps_cpu": frames / cpu_s,
        "fps_wall": frames / wall_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    default_root = REPO_ROOT.parent / "shared" / "fixtures" / "av2" / "sensor" / "val"
    parser.add_argument("--root", type=Path, default=default_root, help="folder of AV2 logs")
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved repeats")
    parser.add_argument("--reference-stride", type=int, default=4)
    parser.add_argument("--json", type=Path, default=None)
    args = parse_args(parser, argv, QUICK_ARGS)
    if not args.root.is_dir():
        print(f"no AV2 logs at {args.root}", file=sys.stderr)
        return 2
    config = GTConfig()
    logs = load_logs(args.root, args.hz)
    fast_gt(logs, config)  # warm-up: imports, caches
    runs: dict[str, Callable[[], int]] = {
        "fast GT": lambda: fast_gt(logs, config),
        "fast sample": lambda: fast_sample(logs, config),
        "reference": lambda: reference(logs, config, args.reference_stride),
    }
    # Rounds interleave the three paths, so a change of load on a shared machine hits all alike.
    times: dict[str, tuple[int, list[float], list[float]]] = {k: (0, [], []) for k in runs}
    ratios = []
    for _ in range(args.rounds):
        rates = {}
        for name, path in runs.items():
            one = timed(path)
            frames, cpu, wall = one.result, one.cpu, one.wall
            times[name] = (frames, [*times[name][1], cpu], [*times[name][2], wall])
            rates[name] = frames / cpu
        ratios.append(rates["fast GT"] / rates["reference"])
    results = {name: summarize(*value) for name, value in times.items()}
    speedup = statistics.median(ratios)
    print(f"{len(logs)} logs, {results['fast GT']['frames']} frames at {args.hz:g} Hz, 1 worker")
    print(f"{'path':<12} {'frames':>7} {'CPU s':>8} {'frames/s (CPU)':>15} {'frames/s (wall)':>16}")
    for name, r in results.items():
        print(
            f"{name:<12} {r['frames']:>7} {r['cpu_s']:>8.3f} {r['fps_cpu']:>15.1f} "
            f"{r['fps_wall']:>16.1f}"
        )
    low, high = min(ratios), max(ratios)
    print(
        f"speed-up fast GT / reference: {speedup:.1f}x (median of {args.rounds} rounds' "
        f"CPU-time ratios; range {low:.1f}-{high:.1f}x)"
    )
    if args.json is not None:
        summary = {"results": results, "speedup": speedup, "round_speedups": ratios}
        args.json.write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    run(main)
