"""`mapdata splits`: how much a split set leaks, with one picture per city.

    mapdata splits --dataset nuscenes|av2 --root ROOT [--version V] --split-set S [--out DIR]

Prints per split its scenes, samples, the share of its samples within 5 m of a training
sample and inside a training sample's ROI, and the median distance to the nearest training
sample; with --out writes the same as `leakage.json` and `<split_set>_<city>.png`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from mapdata.cli.common import parse_roi
from mapdata.errors import InputError
from mapdata.splits.assign import SplitAssignment, assign_splits, training_split_of
from mapdata.splits.leakage import SplitLeakage, is_training_split, split_leakage
from mapdata.splits.options import add_split_set_options, geo_options
from mapdata.splits.tracks import Track

DATASETS = ("nuscenes", "av2")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mapdata splits",
        description="Leakage report of a split set: how close evaluation samples lie to "
        "training samples, per split, with one picture per city.",
    )
    parser.add_argument("--dataset", required=True, choices=DATASETS, help="which dataset")
    parser.add_argument("--root", required=True, type=Path, help="dataset root")
    parser.add_argument("--version", help="nuScenes table folder, e.g. v1.0-trainval")
    add_split_set_options(parser)
    parser.add_argument(
        "--roi",
        type=parse_roi,
        default=(-30.0, -15.0, 30.0, 15.0),
        help="the BEV region a sample sees (default: 60x30)",
    )
    parser.add_argument("--out", type=Path, help="folder for leakage.json and the pictures")
    return parser


def _rows(
    assignment: SplitAssignment, by_scene: dict[str, Track], roi: tuple
) -> tuple[list[SplitLeakage], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Each split's figures against its training split, and per evaluation scene the
    distances to the nearest training sample and the within-ROI flags."""
    rows: list[SplitLeakage] = []
    nearest: dict[str, np.ndarray] = {}
    within: dict[str, np.ndarray] = {}
    for split, names in assignment.splits.items():
        tracks = [by_scene[n] for n in names]
        if is_training_split(split):
            samples = sum(t.num_samples for t in tracks)
            rows.append(SplitLeakage(split, len(tracks), samples, None, None, None))
            continue
        train = [by_scene[n] for n in assignment.splits.get(training_split_of(split), ())]
        row, split_nearest, split_within = split_leakage(split, tracks, train, roi)
        rows.append(row)
        nearest.update(split_nearest)
        within.update(split_within)
    return rows, nearest, within


def _write(
    args: argparse.Namespace,
    assignment: SplitAssignment,
    by_scene: dict[str, Track],
    rows: list[SplitLeakage],
    nearest: dict[str, np.ndarray],
    within: dict[str, np.ndarray],
) -> list[Path]:
    """leakage.json and one picture per city; the paths written."""
    from mapdata.viz.splits import draw_city

    args.out.mkdir(parents=True, exist_ok=True)
    report = {
        "dataset": args.dataset,
        "split_set": args.split_set,
        "provenance": assignment.provenance,
        "roi": list(args.roi),
        "splits": [row.as_dict() for row in rows],
        "scenes": {split: list(names) for split, names in assignment.splits.items()},
        "missing": {split: list(names) for split, names in assignment.missing.items() if names},
        "excluded": list(assignment.excluded),
        "nearest_train_m": {
            scene: [round(float(v), 3) if np.isfinite(v) else None for v in d]
            for scene, d in sorted(nearest.items())
        },
    }
    json_path = args.out / "leakage.json"
    json_path.write_text(json.dumps(report, indent=1) + "\n")
    written = [json_path]
    cities = sorted({by_scene[n].city for names in assignment.splits.values() for n in names})
    for city in cities:
        train: list[Track] = []
        evaluation: dict[str, list[Track]] = {}
        for split, names in assignment.splits.items():
            tracks = [by_scene[n] for n in names if by_scene[n].city == city]
            if is_training_split(split):
                train.extend(tracks)
            else:
                evaluation[split] = tracks
        out = args.out / f"{args.split_set}_{city}.png"
        written.append(
            draw_city(city, train, evaluation, within, f"{args.dataset} {args.split_set}", out)
        )
    return written


def _format_row(row: SplitLeakage) -> str:
    head = f"{row.split:<10} {row.scenes:>7} {row.samples:>8}"
    if row.share_within_5m is None or row.share_within_roi is None:
        return f"{head}  (training split)"
    if row.samples == 0:
        return f"{head}  (no scene of this split under the root)"
    median = "n/a" if row.median_nearest_m is None else f"{row.median_nearest_m:.1f}"
    note = "  (no training sample in some city)" if row.median_nearest_m is None else ""
    return f"{head} {row.share_within_5m:>7.1%} {row.share_within_roi:>7.1%} {median:>9}{note}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:
        return int(stop.code or 0)
    started = time.perf_counter()
    try:
        geo = geo_options(args, args.roi)
        source = importlib.import_module(f"mapdata.converters.{args.dataset}.tracks")
        tracks, official = source.split_source(args.root, args.version)
        assignment = assign_splits(
            args.split_set,
            args.dataset,
            [t.scene for t in tracks],
            official,
            geo=geo,
            tracks=lambda: tracks,
        )
    except (InputError, ValueError) as error:
        print(f"mapdata splits: {error}", file=sys.stderr)
        return 2
    by_scene = {t.scene: t for t in tracks}
    rows, nearest, within = _rows(assignment, by_scene, args.roi)
    print(f"{args.dataset} split set {args.split_set!r} ({assignment.provenance}):")
    print(f"  {'split':<10} {'scenes':>7} {'samples':>8} {'<5 m':>7} {'in ROI':>7} {'median m':>9}")
    for row in rows:
        print(f"  {_format_row(row)}")
    notes = [note for split in assignment.splits for note in assignment.notes(split)]
    for note in dict.fromkeys(notes):  # each once, in order
        print(f"  note: {note}")
    written: list[Path] = []
    if args.out is not None:
        written = _write(args, assignment, by_scene, rows, nearest, within)
    seconds = time.perf_counter() - started
    print(
        f"mapdata splits: {len(assignment.splits)} splits, {len(tracks)} scenes, "
        f"{len(written)} files written, {seconds:.1f} s"
    )
    return 0
