"""Speed-up of the Ray executor with 2 workers over 1, against the local executor in the same run.

    PYTHONPATH=. python scripts/bench_ray.py [--tasks 8] [--frames 6] [--instances 30]
    PYTHONPATH=. python scripts/bench_ray.py --av2 ../shared/fixtures/av2/sensor [--hz 50]

A CPU-bound fake converter (seeded random roads clipped to the patch with shapely, then
`make_sample`: resampling and rasterization, as a real converter ends), or the AV2 converter
on real logs (frames taken from the ego poses at `--hz`), feeds a real CacheWriter. For each
setting (local executor with 1 worker; a local Ray with 1 CPU; one with 2) the script does one
warm-up run (Ray worker start-up and imports are not conversion speed), then `--repeats` timed
runs into fresh directories, and prints the median wall-clock seconds and the ratios. It also
prints `uptime` before and after: on a shared machine the load changes what 2 workers can gain.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import tempfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from benchlib import bench_parser, parse_args, run, timed

# A loopback-only Ray for a benchmark on one machine (read when ray is imported).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

from mapdata.cache.writer import CacheWriter
from mapdata.run import RunOptions, TaskConverter, run_conversion
from mapdata.run.ray import import_ray
from mapdata.sample import make_sample
from mapdata.types import Discard, GTConfig, MapClass, MapInstance, MapSample

CONFIG = GTConfig()
QUICK_ARGS = ("--repeats", "1")
REPO_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class BenchTask:
    scene_id: str
    frames: int
    instances: int


def convert_bench(task: BenchTask, skip_ids: frozenset[str]) -> list[MapSample | Discard]:
    """Seeded random roads around each frame, clipped to the ROI box, as GT instances."""
    box = shapely.box(*CONFIG.roi)
    out: list[MapSample | Discard] = []
    for t in range(task.frames):
        sample_id = f"{task.scene_id}/{t:04d}"
        if sample_id in skip_ids:
            continue
        rng = np.random.default_rng(zlib.crc32(sample_id.encode()))
        steps = rng.normal(0.0, 1.5, (task.instances, 60, 2)).cumsum(axis=1)
        starts = rng.uniform((-40, -20), (40, 20), (task.instances, 1, 2))
        roads = shapely.linestrings(steps + starts)
        outlines = shapely.intersection(
            shapely.boundary(shapely.buffer(roads, 1.0, quad_segs=8)), box
        )
        parts = shapely.get_parts(shapely.line_merge(outlines))
        lines = [np.asarray(p.coords) for p in parts if isinstance(p, shapely.LineString)]
        instances = [
            MapInstance(MapClass(i % 3), line) for i, line in enumerate(lines) if len(line) >= 2
        ]
        out.append(
            make_sample(
                sample_id=sample_id,
                dataset="bench",
                split="val",
                scene_id=task.scene_id,
                location="nowhere",
                timestamp_ns=t,
                ego2global=np.eye(4),
                lidar2ego=None,
                cameras=[],
                instances=instances,
                config=CONFIG,
            )
        )
    return out


@dataclass(frozen=True)
class BenchConverter:
    """The TaskConverter of BenchTasks (nothing to load per worker)."""

    def worker_init(self) -> None:
        pass

    def convert_task(self, task: BenchTask, skip_ids: frozenset[str]) -> list[MapSample | Discard]:
        return convert_bench(task, skip_ids)


@dataclass(frozen=True)
class Workload:
    tasks: Sequence[Any]
    converter: TaskConverter
    dataset: str
    split: str


def fake_workload(tasks: int, frames: int, instances: int) -> Workload:
    scenes = [BenchTask(f"scene-{k:03d}", frames, instances) for k in range(tasks)]
    return Workload(scenes, BenchConverter(), "bench", "val")


def av2_workload(root: Path, hz: float) -> Workload:
    """Every val log under `root`, one sample per pose at `hz` (the fixtures have no sweeps)."""
    try:
        from mapdata.converters import av2
    except ImportError as error:
        raise SystemExit(
            f"--av2 needs the AV2 converter (mapdata.converters.av2): {error}"
        ) from None
    converter = av2.Av2Converter(root, "val", CONFIG, frames="poses", hz=hz)
    return Workload(
        list(converter.list_tasks().tasks), converter.convert_task, converter.name, "val"
    )


def timed_run(work: Workload, executor: str, workers: int) -> tuple[float, int]:
    options = RunOptions(workers=workers, executor=executor)

    def convert() -> Any:
        with CacheWriter(out, CONFIG, work.dataset, work.split) as writer:
            return run_conversion(work.tasks, work.converter, writer, options)

    with tempfile.TemporaryDirectory(prefix="bench-ray-") as out:
        one = timed(convert)
    seconds, summary = one.wall, one.result
    if summary.exit_code != 0 or summary.failures:
        raise SystemExit(f"benchmark run failed: {summary.line()}")
    return seconds, summary.written


def measure(work: Workload, executor: str, workers: int, repeats: int) -> tuple[float, int]:
    """Median seconds over `repeats` runs after a warm-up, and the samples per run."""
    _, samples = timed_run(work, executor, workers)  # warm-up
    times = [timed_run(work, executor, workers)[0] for _ in range(repeats)]
    print(f"  {executor} x{workers}: " + ", ".join(f"{t:.2f}" for t in times) + " s", flush=True)
    return statistics.median(times), samples


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--tasks", type=int, default=8)
    parser.add_argument("--frames", type=int, default=6, help="frames per task")
    parser.add_argument("--instances", type=int, default=30, help="random roads per frame")
    parser.add_argument("--av2", type=Path, default=None, help="AV2 sensor root (has val/)")
    parser.add_argument("--hz", type=float, default=50.0, help="AV2 frames per second of poses")
    parser.add_argument("--repeats", type=int, default=3)
    args = parse_args(parser, argv, QUICK_ARGS)
    ray = import_ray()
    if args.av2 is not None:
        work = av2_workload(args.av2, args.hz)
        what = f"AV2: {len(work.tasks)} logs at {args.hz:g} Hz of poses"
    else:
        work = fake_workload(args.tasks, args.frames, args.instances)
        what = f"fake: {args.tasks} tasks x {args.frames} frames, {args.instances} roads/frame"
    print("uptime before:", subprocess.run(["uptime"], capture_output=True, text=True).stdout)
    medians = {"local x1": measure(work, "local", 1, args.repeats)}
    for cpus in (1, 2):
        ray.init(
            num_cpus=cpus,
            include_dashboard=False,
            logging_level="WARNING",
            runtime_env={"env_vars": {"PYTHONPATH": str(REPO_ROOT)}},
        )
        try:
            medians[f"ray x{cpus}"] = measure(work, "ray", cpus, args.repeats)
        finally:
            ray.shutdown()
    print("uptime after:", subprocess.run(["uptime"], capture_output=True, text=True).stdout)
    print(f"{what}; medians of {args.repeats} runs:")
    for name, (seconds, samples) in medians.items():
        print(f"  {name}: {seconds:.2f} s ({samples / seconds:.1f} samples/s)")
    print(f"speed-up ray x2 / ray x1: {medians['ray x1'][0] / medians['ray x2'][0]:.2f}")
    print(f"ray x1 / local x1 (time ratio): {medians['ray x1'][0] / medians['local x1'][0]:.2f}")
    return 0


if __name__ == "__main__":
    run(main)
