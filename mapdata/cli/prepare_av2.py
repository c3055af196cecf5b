"""`prepare_av2`: convert an Argoverse 2 sensor split into a GT cache.

    prepare_av2 --root ROOT --split SPLIT --out DIR [--frames sensor|poses] [--hz 10]
                [--include-failed-logs] [--workers N] [--limit N] [--overwrite]
                [--num-points N] [--roi 60x30] [--resolution 0.3] [--thickness 3]
                [--executor local|ray [--ray-address ADDRESS]] ...

ROOT holds split folders (ROOT/SPLIT/<log_id>/...) or is the split folder itself (then named
SPLIT). `--frames sensor` (default) makes one sample per lidar sweep with all seven ring-camera
images; `--frames poses` one per 1/hz tick of the ego poses, for logs shipped without sensor
files. Folders of the split that hold no log are named in the summary. Resumable: a rerun into
the same DIR converts only what is missing. Exit codes: 0 done, 1 failed, 2 bad arguments or
bad input (a log with bad input is reported by name and file; the other logs are written).
"""

from __future__ import annotations

import argparse
import sys

from mapdata.cli import prepare
from mapdata.run.clock import process_started

DATASET = "av2"


def build_parser() -> argparse.ArgumentParser:
    return prepare.build_parser(DATASET)


def main(argv: list[str] | None = None) -> int:
    return prepare.main(DATASET, argv)


def run() -> None:
    """The console script: the summary's start-up counts from the process start."""
    sys.exit(prepare.main(DATASET, started=process_started()))


if __name__ == "__main__":
    run()
