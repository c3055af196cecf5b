"""`export_maptr`: a GT cache -> the MapTR code base's info pickle for that split.

    export_maptr --cache CACHE_DIR --root DATASET_ROOT --out FILE.pkl [--can-bus DIR]

FILE.pkl is what hustvl/MapTR maptrv2's `custom_nusc_map_converter.py` (nuScenes:
`{"infos", "metadata"}`) or `custom_av2_map_converter.py` (AV2: `{"samples"}`) write, with the
cache's GT as each sample's `annotation`; point the config's `ann_file`s at it (docs/maptr.md).
DATASET_ROOT is joined in front of every image and lidar path, written as given (relative
paths stay relative, as the baseline's); it must hold the cache's lidar and camera files (and,
for nuScenes, the version's tables, which give `sweeps`). nuScenes' `can_bus` comes from the CAN
bus expansion DIR (default DATASET_ROOT/can_bus); samples without CAN bus data get zeros, counted
in a warning. Exit codes: 0 done, 1 failed (cannot write), 2 bad arguments or bad input (an
`--out` that cannot be written, a root that is not the cache's, a cache lacking what the pickle
needs: the message names it), all checked before the pickle is built.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from mapdata.errors import InputError

PROG = "export_maptr"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="GT cache -> the MapTR code base's info pickle (.pkl)."
    )
    parser.add_argument("--cache", required=True, help="GT cache directory (nuScenes or AV2)")
    parser.add_argument(
        "--root",
        required=True,
        help="dataset root the cache was converted from, as the MapTR config should see it "
        "(joined in front of the cache's relative image and lidar paths)",
    )
    parser.add_argument(
        "--out", required=True, help="info pickle to write (its folder must exist and be writable)"
    )
    parser.add_argument(
        "--can-bus",
        metavar="DIR",
        help="nuScenes CAN bus expansion folder, named can_bus (default: DATASET_ROOT/can_bus; "
        "where absent, can_bus is 18 zeros and a warning counts the samples)",
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (default: shown on stderr)"
    )
    return parser


def out_problem(out: Path) -> str | None:
    """Why the pickle cannot be written at `out` (a directory there, its folder missing, not a
    folder or not writable), or None."""
    if out.is_dir():
        return f"--out {out} is a directory, not a file"
    folder = out.parent
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        return f"--out {out}: its folder {folder} {what}"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"--out {out}: cannot write in {folder}"
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        return f"--out {out}: cannot write in {folder} ({error.strerror or error})"
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    problem = out_problem(Path(args.out))
    if problem is not None:
        print(f"{PROG}: {problem}", file=sys.stderr)
        return 2
    from mapdata.compat.maptr_export import export_maptr  # after parsing: --help stays light

    try:
        summary = export_maptr(
            args.cache,
            args.root,
            args.out,
            can_bus=args.can_bus,
            progress=not args.no_progress,
        )
    except InputError as error:
        print(f"{PROG}: bad input: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{PROG}: cannot write {args.out}: {error}", file=sys.stderr)
        return 1
    for warning in summary.warnings:
        print(f"{PROG}: warning: {warning}", file=sys.stderr)
    rate = summary.num_samples / summary.seconds if summary.seconds > 0 else float("inf")
    print(
        f"exported {summary.num_samples} samples, {summary.num_instances} instances "
        f"({summary.dataset}/{summary.split}; annotation classes {', '.join(summary.classes)}) "
        f"to {summary.out} in {summary.seconds:.2f} s ({rate:.0f} samples/s)"
    )
    return 0


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
