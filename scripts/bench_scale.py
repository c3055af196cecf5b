"""Benchmark: conversion at growing dataset sizes, per executor: time, memory, disk, read rate.

Writes synthetic nuScenes v1.0-trainval (850 scenes x 40 key frames over the 4 city maps at
size 1) and AV2 sensor logs (1,000 logs x 150 frames over 6 cities at size 1) at each
fraction of `--sizes` under `--data` (kept for the next run), converts each with every
`--configs` entry (`local1`, `local2`: the local pool; `ray1`, `ray2`: a local Ray on
127.0.0.1 started by the command) through the real console commands (`python -m
mapdata.cli.prepare_*`, 3 classes), and reports per run: wall time, samples/s (the summary
line's loop rate and the end-to-end rate), the peak RSS (VmHWM) of the driver and of each
worker process, CPU seconds of the process tree, the cache's size on disk, the shuffled read
rate of the cache (a DataLoader over `MapDataset`, 2 workers; from the Parquet shards and from
the flat memory-mapped copy, with the copy's build time) and the load average before and
after. nuScenes converts `train` and `val` as two commands (what a user runs), summed.

Writes `--out`/scale.json, scale.md (the table) and scale.png (time and peak memory against
samples). The growth is the point: time linear in samples, memory per worker flat.

    PYTHONPATH=. python scripts/bench_scale.py --quick
    PYTHONPATH=. python scripts/bench_scale.py --sizes 0.0625,0.25,1 --datasets nuscenes,av2
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path

from benchlib import bench_parser, parse_args, run, shuffled_read_rate

ROOT = Path(__file__).resolve().parent.parent
QUICK_ARGS = (
    "--sizes",
    "1/500",
    "--configs",
    "local1,ray2",
    "--city-scale",
    "0.1",
    "--read-samples",
    "400",
    "--data",
    "/tmp/mapdata-bench-scale-quick",
)
CONFIGS = {"local1": ("local", 1), "local2": ("local", 2), "ray1": ("ray", 1), "ray2": ("ray", 2)}
DATASETS = ("nuscenes", "av2")
SUMMARY = re.compile(r"wrote (\d+) samples.*?([\d.]+) samples/s")
STARTUP = re.compile(r"start-up ([\d.]+) s, conversion ([\d.]+) s")
POLL_S = 0.2
# Ray gives its raylet 30 s to register (fixed in ray/_private/node.py); on an overloaded
# machine it may not, and the command fails before any work: such a run is tried again.
RAY_START_TIMEOUT = "The current node timed out during startup"
RAY_START_ATTEMPTS = 3


@dataclass
class Proc:
    """One process of a run's tree, as last seen in /proc."""

    role: str  # driver, worker, ray (Ray's own services)
    peak_rss_mb: float = 0.0
    cpu_s: float = 0.0


def _role(cmdline: str, is_root: bool) -> str | None:
    if is_root:
        return "driver"
    if "resource_tracker" in cmdline:
        return None
    if "multiprocessing" in cmdline or cmdline.startswith("ray::") or "default_worker" in cmdline:
        return "worker"
    return "ray"


class TreeMonitor:
    """Samples /proc every POLL_S s for the process tree under `pid`: each process's peak
    resident set (VmHWM, the kernel's own high-water mark) and CPU time (utime + stime)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.procs: dict[int, Proc] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._tick = os.sysconf("SC_CLK_TCK")

    def __enter__(self) -> TreeMonitor:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(POLL_S)

    def sample(self) -> None:
        parents: dict[int, int] = {}
        stats: dict[int, list[str]] = {}
        for entry in os.scandir("/proc"):
            if entry.name.isdigit():
                try:
                    stat = Path(entry.path, "stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                parents[int(entry.name)] = int(stat[1])
                stats[int(entry.name)] = stat
        tree = {self.pid}
        grew = True
        while grew:
            more = {p for p, parent in parents.items() if parent in tree and p not in tree}
            tree |= more
            grew = bool(more)
        for pid in tree & stats.keys():
            try:
                status = Path(f"/proc/{pid}/status").read_text()
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            match = re.search(r"VmHWM:\s+(\d+) kB", status)
            role = _role(cmdline, pid == self.pid)
            if match is None or role is None:
                continue
            proc = self.procs.setdefault(pid, Proc(role))
            proc.peak_rss_mb = max(proc.peak_rss_mb, int(match.group(1)) / 1024)
            cpu = (int(stats[pid][11]) + int(stats[pid][12])) / self._tick
            proc.cpu_s = max(proc.cpu_s, cpu)


@dataclass
class Run:
    """One conversion (one or more commands) and what was measured."""

    dataset: str
    size: str  # the fraction of the full size, e.g. "1/16"
    config: str
    samples: int = 0
    wall_s: float = 0.0
    loop_samples_per_s: float = 0.0
    startup_s: float = 0.0
    cpu_s: float = 0.0
    driver_cpu_s: float = 0.0
    worker_cpu_s: list[float] = field(default_factory=list)
    driver_peak_mb: float = 0.0
    worker_peak_mb: list[float] = field(default_factory=list)
    ray_services_mb: float = 0.0
    cache_mb: float = 0.0
    read_samples_per_s: float | None = None
    flat_read_samples_per_s: float | None = None  # the same read from the flat copy
    flat_build_s: float | None = None  # building that copy (once per cache)
    load_before: str = ""
    load_after: str = ""
    commands: list[str] = field(default_factory=list)
    summaries: list[str] = field(default_factory=list)
    error: str = ""  # the end of stderr of a command that failed (the run's later ones skipped)

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s else 0.0


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def size_label(size: Fraction) -> str:
    """The folder suffix scripts/write_scale_datasets.py uses: full, 1-16, ..."""
    return "full" if size == 1 else f"{size.numerator}-{size.denominator}"


def dataset_root(args: argparse.Namespace, dataset: str, size: Fraction) -> Path:
    """DATA/<dataset>-<size>: reused when there (as scripts/write_scale_datasets.py writes
    it), else written with the full-size synthetic writers (`--city-scale` shrinks the
    nuScenes cities, for --quick)."""
    root = args.data / f"{dataset}-{size_label(size)}"
    if root.is_dir():
        return root
    start = time.perf_counter()
    if dataset == "nuscenes":
        from mapdata.synthetic.nuscenes_trainval import write_nuscenes_trainval

        write_nuscenes_trainval(root, float(size), city_scale=args.city_scale, masks=args.masks)
    else:
        from mapdata.synthetic.av2_sensor import write_av2_sensor

        write_av2_sensor(root, float(size))
    print(f"wrote {root} in {time.perf_counter() - start:.1f} s", flush=True)
    return root


def _commands(dataset: str, root: Path, out: Path, executor: str, workers: int) -> list[list[str]]:
    """The console commands of one conversion: every split of the dataset, one each."""
    shared = ["--workers", str(workers), "--executor", executor, "--overwrite"]
    if dataset == "nuscenes":
        module = "mapdata.cli.prepare_nuscenes"
        source = ["--root", str(root), "--version", "v1.0-trainval"]
        splits: tuple[str, ...] = ("train", "val")
    else:
        module, source = "mapdata.cli.prepare_av2", ["--root", str(root)]
        splits = tuple(s for s in ("train", "val", "test") if (root / s).is_dir())
    return [
        [
            sys.executable,
            "-m",
            module,
            *source,
            "--split",
            split,
            "--out",
            str(out / split),
            *shared,
        ]
        for split in splits
    ]


def _env(src: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(src), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    env.pop("RAY_ADDRESS", None)  # a local Ray on this machine, started by the command
    return env


def _add_memory(result: Run, procs: list[Proc]) -> None:
    """Fold one command's processes into the run: CPU summed, peaks the larger of both
    commands' (workers matched largest to largest)."""
    result.cpu_s += sum(p.cpu_s for p in procs)
    result.driver_cpu_s += sum(p.cpu_s for p in procs if p.role == "driver")
    result.worker_cpu_s += [p.cpu_s for p in procs if p.role == "worker"]
    peak = {role: [p.peak_rss_mb for p in procs if p.role == role] for role in ("driver", "ray")}
    result.driver_peak_mb = max([result.driver_peak_mb, *peak["driver"]])
    result.ray_services_mb = max(result.ray_services_mb, sum(peak["ray"]))
    workers = sorted((p.peak_rss_mb for p in procs if p.role == "worker"), reverse=True)
    size = max(len(workers), len(result.worker_peak_mb))
    padded = [values + [0.0] * (size - len(values)) for values in (workers, result.worker_peak_mb)]
    result.worker_peak_mb = [max(a, b) for a, b in zip(*padded, strict=True)]


def convert(dataset: str, root: Path, out: Path, size: Fraction, config: str, src: Path) -> Run:
    """Run the conversion commands of one configuration, monitoring their process trees."""
    executor, workers = CONFIGS[config]
    result = Run(dataset, str(size), config, load_before=_load())
    shutil.rmtree(out, ignore_errors=True)
    conversion_s = 0.0
    for command in _commands(dataset, root, out, executor, workers):
        result.commands.append(
            " ".join(Path(c).name if c == sys.executable else c for c in command)
        )
        for attempt in range(RAY_START_ATTEMPTS):
            start = time.perf_counter()
            process = subprocess.Popen(
                command,
                env=_env(src),
                cwd=src,  # `python -m` puts the working directory first on sys.path
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            with TreeMonitor(process.pid) as monitor:
                stdout, stderr = process.communicate()
            if RAY_START_TIMEOUT not in stderr or attempt + 1 == RAY_START_ATTEMPTS:
                break
            print(f"Ray did not start in time (load {_load()}); again", flush=True)
        result.wall_s += time.perf_counter() - start
        if process.returncode != 0:
            result.error = f"{result.commands[-1]} exited {process.returncode}: " + " / ".join(
                stderr.strip().splitlines()[-3:]
            )
            break
        line = stdout.strip().splitlines()[-1]
        result.summaries.append(line)
        written = SUMMARY.search(line)
        timing = STARTUP.search(line)
        if written is None or timing is None:
            result.error = f"no summary line in the output of {result.commands[-1]}: {line}"
            break
        result.samples += int(written.group(1))
        result.startup_s += float(timing.group(1))
        conversion_s += float(timing.group(2))
        _add_memory(result, list(monitor.procs.values()))
    result.loop_samples_per_s = result.samples / conversion_s if conversion_s else 0.0
    result.cache_mb = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 2**20
    result.load_after = _load()
    return result


def read_rate(cache_dirs: list[Path], samples: int, flat_dir: Path | None = None) -> float:
    """Samples/s of a shuffled DataLoader (2 workers, batches of 32) over the first cache,
    after its first batch (worker start-up), for up to `samples` samples; from the Parquet
    shards, or from the flat memory-mapped copy in `flat_dir` (docs/cache.md) when given."""
    from mapdata.cache.torch import MapDataset

    return shuffled_read_rate(MapDataset(cache_dirs[0], flat_dir=flat_dir), samples)


def flat_build_seconds(cache_dirs: list[Path], flat_dir: Path) -> float:
    """Wall seconds to build the flat copy of the first cache (opening the dataset builds it)."""
    from mapdata.cache.torch import MapDataset

    start = time.perf_counter()
    MapDataset(cache_dirs[0], flat_dir=flat_dir)
    return time.perf_counter() - start


def markdown(runs: list[Run]) -> str:
    """The results as one Markdown table."""
    lines = [
        "| dataset | size | samples | config | wall s | samples/s (loop) | samples/s (end to end) "
        "| start-up s | CPU s: all (driver; workers) | driver peak MB | worker peak MB "
        "| Ray services MB | cache MB "
        "| shuffled read samples/s: Parquet / flat copy (its build s) | load before -> after |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        workers = ", ".join(f"{mb:.0f}" for mb in r.worker_peak_mb) or "(in the driver)"
        if r.error:
            workers += " (FAILED, see scale.json)"
        read = f"{r.read_samples_per_s:,.0f}" if r.read_samples_per_s else ""
        if r.flat_read_samples_per_s:
            read += f" / {r.flat_read_samples_per_s:,.0f} ({r.flat_build_s:.1f})"
        ray = f"{r.ray_services_mb:.0f}" if r.ray_services_mb else ""
        lines.append(
            f"| {r.dataset} | {r.size} | {r.samples:,} | {r.config} | {r.wall_s:.1f} "
            f"| {r.loop_samples_per_s:,.0f} | {r.samples_per_s:,.0f} | {r.startup_s:.1f} "
            f"| {r.cpu_s:.0f} ({r.driver_cpu_s:.0f}; {sum(r.worker_cpu_s):.0f}) "
            f"| {r.driver_peak_mb:.0f} | {workers} | {ray} | {r.cache_mb:.1f} "
            f"| {read} | {r.load_before} -> {r.load_after} |"
        )
    return "\n".join(lines) + "\n"


def plot(runs: list[Run], path: Path) -> None:
    """Wall time and peak memory (driver, largest worker) against samples, one line per
    dataset and configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (time_axis, memory_axis) = plt.subplots(1, 2, figsize=(12, 4.5))
    keys = sorted({(r.dataset, r.config) for r in runs})
    for dataset, config in keys:
        mine = sorted(
            (r for r in runs if (r.dataset, r.config) == (dataset, config)), key=lambda r: r.samples
        )
        samples = [r.samples for r in mine]
        label = f"{dataset} {config}"
        time_axis.plot(samples, [r.wall_s for r in mine], "o-", label=label)
        worker = [max(r.worker_peak_mb, default=r.driver_peak_mb) for r in mine]
        line = memory_axis.plot(samples, worker, "o-", label=f"{label}: largest worker")[0]
        memory_axis.plot(
            samples,
            [r.driver_peak_mb for r in mine],
            "x--",
            color=line.get_color(),
            label=f"{label}: driver",
        )
    time_axis.set(xlabel="samples", ylabel="wall time (s)", title="time against samples")
    memory_axis.set(xlabel="samples", ylabel="peak RSS (MB)", title="peak memory per process")
    for axis in (time_axis, memory_axis):
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def write_results(runs: list[Run], out: Path) -> str:
    """scale.json, scale.md and scale.png of the runs so far in `out`; returns the table."""
    (out / "scale.json").write_text(
        json.dumps([{**asdict(r), "samples_per_s": r.samples_per_s} for r in runs], indent=1)
    )
    table = markdown(runs)
    (out / "scale.md").write_text(table)
    plot(runs, out / "scale.png")
    return table


def _fractions(text: str) -> list[Fraction]:
    try:
        sizes = [Fraction(v) for v in text.split(",") if v]
    except (ValueError, ZeroDivisionError) as error:
        raise argparse.ArgumentTypeError(f"not fractions: {text!r}") from error
    if not sizes or any(not 0 < size <= 1 for size in sizes):
        raise argparse.ArgumentTypeError(f"sizes must be fractions in (0, 1], got {text!r}")
    return sizes


def _plan(text: str) -> list[tuple[str, Fraction, str]]:
    """`dataset:size:config,...` (e.g. `nuscenes:1:ray2,av2:1/4:local2`): runs in this order."""
    plan = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) != 3 or parts[0] not in DATASETS or parts[2] not in CONFIGS:
            raise argparse.ArgumentTypeError(
                f"bad run {item!r}: expected DATASET:SIZE:CONFIG with a dataset of "
                f"{list(DATASETS)} and a config of {list(CONFIGS)}"
            )
        plan.append((parts[0], _fractions(parts[1])[0], parts[2]))
    return plan


def _default_masks() -> Path | None:
    fixtures = os.environ.get("MAPDATA_FIXTURES")
    path = Path(fixtures) / "nuscenes" / "maps" if fixtures else None
    return path if path is not None and path.is_dir() else None


def _names(choices: tuple[str, ...] | dict[str, object]) -> Callable[[str], list[str]]:
    def parse(text: str) -> list[str]:
        names = [v for v in text.split(",") if v]
        unknown = sorted(set(names) - set(choices))
        if unknown or not names:
            raise argparse.ArgumentTypeError(
                f"unknown {unknown or text!r}; expected {sorted(choices)}"
            )
        return names

    return parse


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser(__doc__, QUICK_ARGS)
    parser.add_argument(
        "--sizes",
        type=_fractions,
        default=_fractions("1/16,1/4,1"),
        help="fractions of the full datasets (default: 1/16,1/4,1)",
    )
    parser.add_argument(
        "--datasets", type=_names(DATASETS), default=list(DATASETS), help="default: nuscenes,av2"
    )
    parser.add_argument(
        "--configs",
        type=_names(CONFIGS),
        default=list(CONFIGS),
        help="default: local1,local2,ray1,ray2",
    )
    parser.add_argument(
        "--plan",
        type=_plan,
        default=None,
        help="the runs as DATASET:SIZE:CONFIG,... in order, instead of every dataset x size x "
        "config (e.g. nuscenes:1:local1,nuscenes:1:ray2)",
    )
    parser.add_argument(
        "--data",
        type=Path,
        default=Path("/tmp/mapdata-bench-scale"),
        help="where the synthetic datasets are written and kept",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="results folder (default: DATA/results)"
    )
    parser.add_argument(
        "--src",
        type=Path,
        default=ROOT,
        help="the mapdata checkout whose commands run (default: this one; another tree "
        "measures a baseline)",
    )
    parser.add_argument(
        "--city-scale",
        type=float,
        default=1.0,
        help="nuScenes city extent, a share of the real one (default: 1)",
    )
    parser.add_argument(
        "--masks",
        type=Path,
        default=_default_masks(),
        help="nuScenes semantic-prior masks to trace the roads from (default: "
        "$MAPDATA_FIXTURES/nuscenes/maps when there; else grid cities)",
    )
    parser.add_argument(
        "--read-samples",
        type=int,
        default=20000,
        help="samples of the shuffled read (default: 20000)",
    )
    args = parse_args(parser, argv, QUICK_ARGS)
    out = args.out or args.data / "results"
    out.mkdir(parents=True, exist_ok=True)
    runs: list[Run] = []
    plan = args.plan or [
        (dataset, size, config)
        for dataset in args.datasets
        for size in args.sizes
        for config in args.configs
    ]
    for dataset, size, config in plan:
        root = dataset_root(args, dataset, size)
        cache = args.data / "caches" / f"{dataset}-{size_label(size)}-{config}"
        result = convert(dataset, root, cache, size, config, args.src)
        caches = sorted(p for p in cache.iterdir() if p.is_dir()) if cache.is_dir() else []
        same = [r for r in runs if (r.dataset, r.size) == (result.dataset, result.size)]
        if not result.error and not any(r.read_samples_per_s for r in same):
            # the caches of every configuration hold the same samples: read one
            result.read_samples_per_s = read_rate(caches, args.read_samples)
            flat_dir = cache.with_name(cache.name + "-flat")
            result.flat_build_s = flat_build_seconds(caches, flat_dir)
            result.flat_read_samples_per_s = read_rate(caches, args.read_samples, flat_dir)
        runs.append(result)
        print(
            f"{dataset} {size} {config}: {result.samples} samples, "
            f"{result.wall_s:.1f} s, workers {result.worker_peak_mb} MB, "
            f"driver {result.driver_peak_mb:.0f} MB, load {result.load_after}"
            + (f"; FAILED: {result.error}" if result.error else ""),
            flush=True,
        )
        if result.read_samples_per_s is None:  # keep the cache that was read only
            shutil.rmtree(cache, ignore_errors=True)
        table = write_results(runs, out)  # after every run: an interrupted plan keeps its runs
    print(table)
    print(f"results in {out}/scale.json, scale.md, scale.png")
    failed = [f"{r.dataset} {r.size} {r.config}" for r in runs if r.error]
    if failed:
        print(f"FAILED runs: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    run(main)
