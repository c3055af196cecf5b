"""`mapdata`: the umbrella command, `mapdata show | inspect | demo ...`.

Each subcommand is its own `main(argv) -> int`, imported only when asked for, so that
`mapdata --help` is instant and one subcommand's dependencies never break another.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mapdata import __version__

# subcommand -> (module, function, one-line help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "show": ("mapdata.cli.show", "main", "draw one cached sample (and predictions) as a PNG"),
    "inspect": (
        "mapdata.cli.inspect_cmd",
        "inspect_main",
        "summarize a cache: manifest, per-class statistics, sizes (--verify: checksums)",
    ),
    "splits": (
        "mapdata.cli.splits_cmd",
        "main",
        "leakage report of a split set (official, streammapnet, lilja-*, geo) with pictures",
    ),
    "demo": (
        "mapdata.demo",
        "main",
        "the whole pipeline on built-in synthetic data: convert, train, evaluate, show",
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mapdata",
        description="Vectorized HD-map ground truth: look at caches and run the demo.",
        epilog="Run `mapdata COMMAND --help` for a command's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"mapdata {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, _, summary) in COMMANDS.items():
        # Options belong to the subcommand's own parser: everything after the name is its argv.
        commands.add_parser(name, help=summary, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        known = parser.parse_args(argv[:1])
    except SystemExit as stop:  # --help, --version (0) or a bad command (2)
        return int(stop.code or 0)
    module_name, function_name, _ = COMMANDS[known.command]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name != module_name:
            raise
        print(
            f"mapdata {known.command}: not available in this installation "
            f"({module_name} is missing)",
            file=sys.stderr,
        )
        return 1
    return int(getattr(module, function_name)(argv[1:]))


def run() -> None:
    sys.exit(main())


if __name__ == "__main__":
    run()
