"""Benchmark: the demo's synthetic datasets written with rendered camera images, against the
same writers with placeholder files, in the same run: seconds, images per second, disk.

Writes the demo's synthetic nuScenes (8 scenes x 20 samples, six cameras at
`nuscenes_images.DEFAULT_IMAGES`) and its two synthetic AV2 logs (30 sweeps, seven ring
cameras at 20 Hz at `av2_images.DEFAULT_IMAGES`), once with `images=None` (empty or 8 x 8
placeholder images, native calibration) and once rendered; one process, sequential.

    PYTHONPATH=. python scripts/bench_synthetic_images.py [--scenes 8] [--sweeps 30] [--quick]
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from benchlib import bench_parser, parse_args, run, timed

from mapdata.synthetic import av2_images, nuscenes_images
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.synthetic.camera_render import ImageSettings
from mapdata.synthetic.nuscenes import write_nuscenes

QUICK_ARGS = ("--scenes", "2", "--samples-per-scene", "5", "--sweeps", "5")
COLUMNS = (
    "dataset", "images", "scale", "samples", "write s (wall / CPU)", "images/s", "JPEG MB",
    "KB per sample",
)  # fmt: skip


def _write_nuscenes(root: Path, args, images: ImageSettings | None) -> int:
    """The demo's synthetic nuScenes; returns its number of samples."""
    info = write_nuscenes(
        root, num_scenes=args.scenes, samples_per_scene=args.samples_per_scene, images=images
    )
    return info.num_samples


def _write_av2(root: Path, args, images: ImageSettings | None) -> int:
    """The demo's two synthetic AV2 logs; returns their number of lidar sweeps."""
    logs = [
        SyntheticAv2Log(f"log-{i}", seed=i, city=city, num_sweeps=args.sweeps, images=images)
        for i, city in enumerate(["PIT", "MIA"])
    ]
    write_av2_split(root, "val", logs)
    return len(logs) * args.sweeps


def _jpegs(root: Path) -> tuple[int, int]:
    """(number, total bytes) of the JPEG files under `root`."""
    sizes = [p.stat().st_size for p in root.rglob("*.jpg")]
    return len(sizes), sum(sizes)


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--scenes", type=int, default=8, help="nuScenes scenes (demo: 8)")
    parser.add_argument(
        "--samples-per-scene", type=int, default=20, help="nuScenes samples per scene (demo: 20)"
    )
    parser.add_argument("--sweeps", type=int, default=30, help="AV2 sweeps per log (demo: 30)")
    args = parse_args(parser, argv, QUICK_ARGS)
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    writers = (
        ("nuscenes", _write_nuscenes, nuscenes_images.DEFAULT_IMAGES),
        ("av2", _write_av2, av2_images.DEFAULT_IMAGES),
    )
    with tempfile.TemporaryDirectory() as tmp:
        for dataset, write, settings in writers:
            for images in (None, settings):
                root = Path(tmp) / f"{dataset}-{images is not None}"
                result = timed(
                    lambda root=root, write=write, images=images: write(root, args, images)
                )
                count, size = _jpegs(root)
                samples = result.result
                kind = "rendered" if images else "placeholders"
                cells = (
                    dataset,
                    f"{count} {kind}",
                    f"{images.scale}" if images else "-",
                    str(samples),
                    f"{result.wall:.1f} / {result.cpu:.1f}",
                    f"{count / result.wall:.0f}" if images else "-",
                    f"{size / 1e6:.1f}",
                    f"{size / 1e3 / samples:.0f}",
                )
                print("| " + " | ".join(cells) + " |", flush=True)
                shutil.rmtree(root)
    return 0


if __name__ == "__main__":
    run(main)
