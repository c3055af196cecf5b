"""The `prepare_<dataset>` commands, one generic flow over the converter registry.

    prepare_<dataset> <dataset options> --out DIR [ground-truth options] [run options]

Progress on stderr, a one-line summary at the end (with what was left out, counted and named).
Exit codes: 0 done, 1 a task failed, 2 bad arguments or bad input (a task with bad input is
reported by name and file; the other tasks are written). Rerunning resumes where a previous
run stopped.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mapdata.cli.common import (
    add_conversion_options,
    config_from_args,
    convert_to_cache,
    validate_conversion_args,
)
from mapdata.converters.registry import get_converter
from mapdata.errors import InputError


def build_parser(dataset: str) -> argparse.ArgumentParser:
    """The options of one dataset's converter, then --out and the shared options."""
    converter = get_converter(dataset)
    parser = argparse.ArgumentParser(
        prog=f"prepare_{dataset}",
        description=f"{dataset} -> vectorized map GT cache.",
    )
    converter.add_arguments(parser)
    parser.add_argument("--out", required=True, type=Path, help="cache directory (required)")
    add_conversion_options(parser, default_origin=converter.default_origin)
    return parser


def main(dataset: str, argv: list[str] | None = None, started: float | None = None) -> int:
    """Convert one split of `dataset` into the cache at --out; the exit code. The summary's
    start-up counts from `started` (time.time(); a console script: its process start),
    by default from this call."""
    started = time.time() if started is None else started
    parser = build_parser(dataset)
    args = parser.parse_args(argv)
    prog = parser.prog

    def fail(message: str) -> int:
        print(f"{prog}: {message}", file=sys.stderr)
        return 2

    problem = validate_conversion_args(args)
    if problem is not None:
        return fail(problem)
    try:
        config = config_from_args(args)
        converter = get_converter(dataset).from_args(args, config)
    except ValueError as error:
        return fail(str(error))
    try:
        listing = converter.list_tasks()
    except ValueError as error:  # a split the dataset version does not have
        return fail(str(error))
    except InputError as error:
        return fail(f"bad input: {error}")
    try:
        summary = convert_to_cache(
            args, config, converter, listing.tasks, desc=f"{prog} {args.split}", started=started
        )
    except InputError as error:  # a cache of another config, say
        return fail(f"bad input: {error}")
    notes = "".join(f", {note}" for note in listing.notes)
    print(f"{prog}: {summary.line()}{notes}")
    return summary.exit_code
