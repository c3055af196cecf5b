"""MapGR training speed, an old source tree against this one, interleaved on the same machine.

    PYTHONPATH=. python scripts/bench_mapgr.py --old /tmp/old [--repeats 5] [--steps 12]

`--old` is a checkout of another commit (e.g. `git archive 92a0b28 | tar -x -C /tmp/old`).
Both trees train the same model configurations on the same synthetic road scenes (each tree
writes them into a cache of its own format; 200 x 100 mask, 20 points, batch 4) through their
own `mapdata.mapgr.train.train`, each run
in a fresh child process with PYTHONPATH set to its tree; old and new alternate repeat by
repeat so that the machine's load hits both alike. Each run's number is `train`'s median
seconds per step (data, degradation, forward, loss, backward, optimizer step), by the wall
clock or (`--clock cpu`) the process's CPU time; the table shows the median over the repeats.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

from benchlib import bench_parser, parse_args, run

from mapdata.mapgr.presets import PRESETS

QUICK_ARGS = ("--repeats", "1", "--steps", "4", "--threads", "1", "--clock", "cpu")

# Model configurations to time (ModelConfig fields; both trees know them).
CONFIGS: dict[str, dict[str, object]] = {
    "demo before (64-d, GRL hidden 256)": {"embed_dims": 64, "grl_hidden": 256},
    "cpu-small preset": asdict(PRESETS["cpu-small"].model),
}

# Each tree writes its own copy of the same road scenes (cache formats differ across commits).
_WRITE_CACHE = """
import sys
from pathlib import Path
from mapdata.types import GTConfig
try:
    from mapdata.synthetic.road_scenes import write_road_cache
except ImportError:  # before the road scenes moved into the package
    from scripts.ablate_mapgr import write_synthetic_cache as write_road_cache
write_road_cache(Path(sys.argv[1]), 32, seed=0, config=GTConfig())
"""

_CHILD = """
import json, sys, time
from mapdata.mapgr.config import ModelConfig
from mapdata.mapgr.train import TrainConfig, train
spec = json.loads(sys.argv[1])
if spec["clock"] == "cpu":  # both trees time a step with time.perf_counter
    time.perf_counter = time.process_time
model = ModelConfig(**spec["model"])
config = TrainConfig(data=spec["data"], out=spec["out"], steps=spec["steps"], batch_size=4,
                     seed=0, threads=spec["threads"], progress=False, model=model)
print(json.dumps({"seconds_per_step": train(config).seconds_per_step}))
"""


def _child(tree: Path, code: str, argument: str) -> str:
    """Run `code` with `tree` first on sys.path; its stdout."""
    result = subprocess.run(
        [sys.executable, "-c", code, argument],
        env={**os.environ, "PYTHONPATH": str(tree)},
        cwd=tree,  # `python -c` puts the working directory first on sys.path
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        raise RuntimeError(f"{tree}: benchmark child failed:\n{result.stderr[-2000:]}")
    return result.stdout


def time_once(
    tree: Path,
    model: dict[str, object],
    data: Path,
    out: Path,
    steps: int,
    threads: int,
    clock: str,
) -> float:
    """Median seconds per step of one training run of `tree`'s code, in a child process."""
    spec = {"model": model, "data": str(data), "out": str(out), "steps": steps}
    spec["threads"] = threads
    spec["clock"] = clock
    stdout = _child(tree, _CHILD, json.dumps(spec))
    return float(json.loads(stdout.strip().splitlines()[-1])["seconds_per_step"])


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument(
        "--old", type=Path, help="source tree of the old commit (default: time this tree only)"
    )
    parser.add_argument("--new", type=Path, default=Path.cwd(), help="source tree (default: .)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per tree and config")
    parser.add_argument("--steps", type=int, default=12, help="training steps per run")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall: elapsed time; cpu: the process's CPU time, steadier on a loaded machine "
        "(use with --threads 1) (default: %(default)s)",
    )
    parser.add_argument("--json", type=Path, help="also write the results as JSON")
    args = parse_args(parser, argv, QUICK_ARGS)
    trees = {"new": args.new.resolve()}
    if args.old is not None:
        trees = {"old": args.old.resolve(), **trees}
    times: dict[str, dict[str, list[float]]] = {c: {t: [] for t in trees} for c in CONFIGS}
    with tempfile.TemporaryDirectory(prefix="bench_mapgr-") as tmp:
        caches = {name: Path(tmp) / f"cache-{name}" for name in trees}
        for name, tree in trees.items():
            _child(tree, _WRITE_CACHE, str(caches[name]))
        for repeat in range(args.repeats):
            for name, model in CONFIGS.items():
                for tree_name, tree in trees.items():
                    out = Path(tmp) / f"run-{repeat}-{list(CONFIGS).index(name)}-{tree_name}"
                    data = caches[tree_name]
                    seconds = time_once(
                        tree, model, data, out, args.steps, args.threads, args.clock
                    )
                    times[name][tree_name].append(seconds)
                    print(
                        f"repeat {repeat}: {name}, {tree_name}: {1000 * seconds:.0f} ms/step",
                        file=sys.stderr,
                    )
    rows = {
        name: {tree: 1000 * statistics.median(values) for tree, values in by_tree.items()}
        for name, by_tree in times.items()
    }
    if args.old is None:
        print("| configuration | ms/step |")
        print("|---|---:|")
        for name, row in rows.items():
            print(f"| {name} | {row['new']:.0f} |")
    else:
        print("| configuration | old ms/step | new ms/step | speed-up |")
        print("|---|---:|---:|---:|")
        for name, row in rows.items():
            speedup = row["old"] / row["new"]
            print(f"| {name} | {row['old']:.0f} | {row['new']:.0f} | {speedup:.2f}x |")
        demo_old = rows["demo before (64-d, GRL hidden 256)"]["old"]
        demo_new = rows["cpu-small preset"]["new"]
        print(
            f"demo as shipped (old demo model on old code -> cpu-small on new code): "
            f"{demo_old:.0f} -> {demo_new:.0f} ms/step, {demo_old / demo_new:.2f}x"
        )
    if args.json:
        args.json.write_text(json.dumps({"ms_per_step": rows, "runs": times}, indent=2))
    return 0


if __name__ == "__main__":
    run(main)
