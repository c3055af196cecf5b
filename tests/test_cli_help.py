"""Every command's `--help`: light (no torch, devkit or plotting import) and complete (every
option says its default)."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest

from tests.conftest import REPO_ROOT

# module -> its parser factory; the console scripts of pyproject.toml and mapdata's commands.
PARSERS = {
    "mapdata.cli.prepare_nuscenes": "build_parser",
    "mapdata.cli.prepare_av2": "build_parser",
    "mapdata.cli.evaluate_map": "build_parser",
    "mapdata.cli.train_mapgr": "_parser",
    "mapdata.cli.import_maptr_results": "build_parser",
    "mapdata.cli.export_maptr": "build_parser",
    "mapdata.cli.main": "build_parser",
    "mapdata.cli.show": "build_parser",
    "mapdata.cli.inspect_cmd": "build_parser",
}
HEAVY = ("torch", "nuscenes", "av2", "matplotlib", "sklearn")

PROBE = """
import importlib, json, sys
module = importlib.import_module(sys.argv[1])
getattr(module, sys.argv[2])().format_help()
print(json.dumps(sorted(name for name in sys.argv[3:] if name in sys.modules)))
"""


@pytest.mark.parametrize("module", sorted(PARSERS))
def test_help_imports_no_heavy_module(module: str) -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, module, PARSERS[module], *HEAVY],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        check=True,
    )
    assert json.loads(out.stdout) == [], f"{module}'s --help imports {out.stdout.strip()}"


def test_the_probe_sees_a_heavy_import() -> None:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, "mapdata.cli.prepare_av2", "build_parser", "json"],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        check=True,
    )
    assert json.loads(out.stdout) == ["json"]


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    skip = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
    return [a for a in parser._actions if a.option_strings and not isinstance(a, skip)]


@pytest.mark.parametrize("module", sorted(PARSERS))
def test_every_option_says_its_default(module: str) -> None:
    parser = getattr(importlib.import_module(module), PARSERS[module])()
    for action in _options(parser):
        text = action.help or ""
        assert "default" in text or action.required, f"{module} {action.option_strings[0]}"
        assert text, f"{module} {action.option_strings[0]} has no help"


def test_conversion_options_print_their_defaults_readably() -> None:
    parser = importlib.import_module("mapdata.cli.prepare_nuscenes").build_parser()
    text = " ".join(parser.format_help().split())
    assert "(default: 60x30)" in text and "(-30.0" not in text
    for flag, default in (
        ("--origin", "lidar"),
        ("--executor", "local"),
        ("--fill-ped-crossing", "off"),
    ):
        action = next(a for a in _options(parser) if flag in a.option_strings)
        assert f"default: {default}" in (action.help or "") % {"default": action.default}
    av2 = importlib.import_module("mapdata.cli.prepare_av2").build_parser()
    origin = next(a for a in _options(av2) if "--origin" in a.option_strings)
    assert "default: ego" in (origin.help or "") % {"default": origin.default}
    split = next(a for a in _options(av2) if "--split" in a.option_strings)
    assert split.help and "required" in split.help
