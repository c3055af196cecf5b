"""Benchmark: start-up of every console script (`--help`) and of a one-scene conversion.

Each console script's `--help` runs in a fresh interpreter `--repeats` times; the CPU time
(user + system, of the child) and the wall time are medians. Beside them, in the same run, the
baselines: a bare interpreter, and the imports every command paid before the registry imported
one dataset only (both converters with both devkits, as the old registry scan did; torch, as
the old `mapdata.compat` and `train_mapgr --help` did). Then one small synthetic scene is
converted per dataset (`--workers 1`), with the command's wall time and the start-up /
conversion split of its summary line. `--before DIR` (a tree holding an older `mapdata/`, e.g.
`git archive d03c954 mapdata | tar -x -C DIR`) times that version's `--help` in the same run.

    PYTHONPATH=. python scripts/bench_startup.py [--repeats 5] [--before DIR] [--quick]
                                                 [--markdown]
"""

from __future__ import annotations

import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchlib import bench_parser, parse_args, run

from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.synthetic.nuscenes import write_nuscenes

QUICK_ARGS = ("--repeats", "3")
REPORT_ARGS = ("--markdown",)
ROOT = Path(__file__).resolve().parent.parent
SCRIPTS = {
    "prepare_nuscenes": "mapdata.cli.prepare_nuscenes",
    "prepare_av2": "mapdata.cli.prepare_av2",
    "evaluate_map": "mapdata.cli.evaluate_map",
    "train_mapgr": "mapdata.cli.train_mapgr",
    "import_maptr_results": "mapdata.cli.import_maptr_results",
    "export_maptr": "mapdata.cli.export_maptr",
    "mapdata": "mapdata.cli.main",
}
BASELINES = {
    "bare interpreter": "pass",
    "before: both converters and devkits (old registry scan)": (
        "import mapdata.converters.nuscenes.scene, mapdata.converters.av2.gt"
    ),
    "before: torch (old mapdata.compat, train_mapgr)": "import torch",
}
SUMMARY = re.compile(r"start-up ([\d.]+) s, conversion ([\d.]+) s\), ([\d.]+) samples/s")


def _timed(argv: list[str], path: Path = ROOT) -> tuple[float, float, str]:
    """(child CPU s, wall s, stdout) of one command run to completion, `path` first on the
    import path."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(path)}
    done = subprocess.run(argv, capture_output=True, text=True, cwd=path, env=env, check=True)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall, done.stdout


def _median_run(argv: list[str], repeats: int, path: Path = ROOT) -> tuple[float, float]:
    """Median (CPU s, wall s) of `repeats` runs after one warm-up run (file cache filled)."""
    _timed(argv, path)
    runs = [_timed(argv, path)[:2] for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def _conversions(tmp: Path) -> dict[str, tuple[float, float, str]]:
    """Per dataset: (CPU s, wall s, summary line) of converting one small synthetic scene."""
    nuscenes = tmp / "nuscenes"
    write_nuscenes(nuscenes, num_scenes=2, samples_per_scene=4, seed=5, mask_resolution=None)
    write_av2_log(tmp / "av2" / "val", SyntheticAv2Log("log-a", seed=1, num_sweeps=4))
    commands = {
        "nuscenes": [
            "mapdata.cli.prepare_nuscenes",
            *("--root", str(nuscenes), "--version", "v1.0-mini", "--split", "mini_train"),
        ],
        "av2": ["mapdata.cli.prepare_av2", "--root", str(tmp / "av2"), "--split", "val"],
    }
    found = {}
    for name, (module, *argv) in commands.items():
        out = tmp / f"cache-{name}"
        cpu, wall, stdout = _timed(
            [sys.executable, "-m", module, *argv, "--out", str(out), "--workers", "1"]
        )
        found[name] = (cpu, wall, stdout.strip().splitlines()[-1])
    return found


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument("--repeats", type=int, default=5, help="runs per command (default: 5)")
    parser.add_argument("--markdown", action="store_true", help="print Markdown tables")
    parser.add_argument(
        "--before",
        type=Path,
        default=None,
        help="a tree with an older mapdata/ whose --help is timed too (default: none)",
    )
    args = parse_args(parser, argv, QUICK_ARGS)
    rows = []
    for name, code in BASELINES.items():
        rows.append((name, *_median_run([sys.executable, "-c", code], args.repeats)))
    for name, module in SCRIPTS.items():
        command = [sys.executable, "-m", module, "--help"]
        if args.before is not None:
            before = _median_run(command, args.repeats, args.before.resolve())
            rows.append((f"{name} --help, before", *before))
        rows.append((f"{name} --help", *_median_run(command, args.repeats)))
    with tempfile.TemporaryDirectory() as tmp:
        conversions = _conversions(Path(tmp))
    load = os.getloadavg()[0]
    if args.markdown:
        print(f"load average {load:.1f}, {args.repeats} runs each (medians)\n")
        print("| command | CPU s | wall s |\n|---|---|---|")
        for name, cpu, wall in rows:
            print(f"| {name} | {cpu:.2f} | {wall:.2f} |")
        print("\n| one-scene conversion | CPU s | wall s | summary |\n|---|---|---|---|")
        for name, (cpu, wall, line) in conversions.items():
            print(f"| prepare_{name} | {cpu:.2f} | {wall:.2f} | {_timing(line)} |")
        return 0
    print(f"load average {load:.1f}; medians of {args.repeats} runs")
    for name, cpu, wall in rows:
        print(f"{name:60s} CPU {cpu:5.2f} s  wall {wall:5.2f} s")
    for name, (cpu, wall, line) in conversions.items():
        print(f"prepare_{name} (one scene) CPU {cpu:5.2f} s  wall {wall:5.2f} s: {_timing(line)}")
    return 0


def _timing(line: str) -> str:
    match = SUMMARY.search(line)
    if match is None:
        return line
    startup, conversion, rate = match.groups()
    return f"start-up {startup} s, conversion {conversion} s, {rate} samples/s"


if __name__ == "__main__":
    run(main)
