"""Benchmark the core: resample, permute and rasterize vs the baselines' per-point shapely loop.

Realistic size: 30 instances of ~40 vertices per sample (a third of them closed rings, as
crossings). Medians over repeats; the baseline runs in the same process on the same input.
Times are this process's CPU time on one core (OpenCV and BLAS limited to one thread), so a
busy machine does not distort them.

    OMP_NUM_THREADS=1 python scripts/bench_core.py [--samples 300] [--repeats 5] [--quick]
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import shapely
from benchlib import bench_parser, medians, parse_args, run

from mapdata.permute import permute
from mapdata.raster import rasterize
from mapdata.resample import resample
from mapdata.types import GTConfig

Sample = tuple[list[np.ndarray], np.ndarray, np.ndarray]
QUICK_ARGS = ("--samples", "60", "--repeats", "3")


def make_samples(count: int, seed: int = 0) -> list[Sample]:
    """Random-walk polylines (open) and star-shaped rings (closed) inside the default ROI."""
    rng = np.random.default_rng(seed)
    samples: list[Sample] = []
    for _ in range(count):
        lines: list[np.ndarray] = []
        closed = np.zeros(30, dtype=bool)
        classes = rng.integers(0, 3, size=30).astype(np.int8)
        for i in range(30):
            vertices = int(rng.integers(30, 50))
            if i % 3 == 0:
                angles = np.sort(rng.uniform(0, 2 * np.pi, vertices - 1))
                radius = rng.uniform(1, 4, vertices - 1)
                centre = rng.uniform([-25, -12], [25, 12])
                ring = centre + np.stack([np.cos(angles), np.sin(angles)], 1) * radius[:, None]
                lines.append(np.concatenate([ring, ring[:1]]))
                closed[i] = True
                classes[i] = 1
            else:
                steps = rng.normal(0, 1.0, (vertices, 2)) + [1.0, 0.0]
                lines.append(np.cumsum(steps, axis=0) + rng.uniform([-30, -15], [0, 15]))
        samples.append((lines, closed, classes))
    return samples


def baseline_resample(lines: list[np.ndarray], num_points: int) -> np.ndarray:
    """The baselines' style: one LineString.interpolate call per point, in Python."""
    out = []
    for line in lines:
        geom = shapely.LineString(line)
        distances = np.linspace(0, geom.length, num_points)
        out.append(np.array([list(geom.interpolate(d).coords) for d in distances]).reshape(-1, 2))
    return np.stack(out)


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    args = parse_args(parser, argv, QUICK_ARGS)
    cv2.setNumThreads(1)
    config = GTConfig()
    samples = make_samples(args.samples)
    instances = 30 * len(samples)
    cases: dict[str, Callable[[], object]] = {
        "resample (ours, vectorized)": lambda: [
            resample(s[0], config.num_points, config.roi) for s in samples
        ],
        "resample (baseline per-point loop)": lambda: [
            baseline_resample(s[0], config.num_points) for s in samples
        ],
        "permute maptr_v2": lambda: [
            permute(s[0], s[1], config.num_points, "maptr_v2", config.roi) for s in samples
        ],
        "permute full": lambda: [
            permute(s[0], s[1], config.num_points, "full", config.roi) for s in samples
        ],
        "rasterize 3x200x100": lambda: [rasterize(s[2], s[0], s[1], config) for s in samples],
    }
    seconds = {name: medians(fn, args.repeats).cpu for name, fn in cases.items()}
    speedup = seconds["resample (baseline per-point loop)"] / seconds["resample (ours, vectorized)"]
    rows = [
        (name, instances / sec, len(samples) / sec, sec * 1e3 / len(samples))
        for name, sec in seconds.items()
    ]
    print(
        f"| core op ({args.samples} samples x 30 instances, median of {args.repeats}) "
        "| instances/s | samples/s | ms/sample |"
    )
    print("|---|---:|---:|---:|")
    for name, per_instance, per_sample, ms in rows:
        print(f"| {name} | {per_instance:,.0f} | {per_sample:,.0f} | {ms:.3f} |")
    print(f"\nresample speed-up over the per-point loop: {speedup:.1f}x")
    print(f"rasterize: {len(samples) / seconds['rasterize 3x200x100']:,.0f} samples/s on one core")
    return 0


if __name__ == "__main__":
    run(main)
