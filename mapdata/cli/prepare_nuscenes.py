"""`prepare_nuscenes`: convert a nuScenes split into a mapdata Parquet cache.

    prepare_nuscenes --root DATAROOT --version v1.0-trainval --split val --out DIR [options]

Progress on stderr, a one-line summary at the end; exit 0 done, 1 a task failed, 2 bad
arguments or bad input. Rerunning resumes where a previous run stopped. `--executor ray`
runs the scenes on Ray (docs/ray.md).
"""

from __future__ import annotations

import argparse
import sys

from mapdata.cli import prepare
from mapdata.run.clock import process_started

DATASET = "nuscenes"


def build_parser() -> argparse.ArgumentParser:
    return prepare.build_parser(DATASET)


def main(argv: list[str] | None = None) -> int:
    return prepare.main(DATASET, argv)


def run() -> None:
    """The console script: the summary's start-up counts from the process start."""
    sys.exit(prepare.main(DATASET, started=process_started()))


if __name__ == "__main__":
    run()
