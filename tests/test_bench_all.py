"""scripts/bench_all.py: the quick and report arguments each script declares, missing and
failing scripts reported, one Markdown file with the machine and every table; and the
scripts/benchlib.py helpers every bench_*.py uses."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import REPO_ROOT

BENCH_ALL = REPO_ROOT / "scripts" / "bench_all.py"


def _load_benchlib() -> ModuleType:
    spec = importlib.util.spec_from_file_location("benchlib", REPO_ROOT / "scripts" / "benchlib.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


benchlib = _load_benchlib()

# A stand-in benchmark: declares its arguments (a `--help` would fail: bench_all never asks)
# and prints its argv as a table.
FAKE = """
import sys
{declarations}
if "--help" in sys.argv:
    sys.exit(99)
print("| {name} | argv |")
print("|---|---|")
print("| args | " + " ".join(sys.argv[1:]) + " |")
print()
print("plain   aligned   report")
sys.exit({code})
"""


def fake(scripts: Path, name: str, declarations: str = "", code: int = 0) -> None:
    text = FAKE.format(declarations=declarations, name=name, code=code)
    if code:
        text = text.replace("sys.exit(", "print('boom in ' + __file__, file=sys.stderr); sys.exit(")
    (scripts / f"bench_{name}.py").write_text(textwrap.dedent(text))


def run_bench_all(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(BENCH_ALL), *map(str, args)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
        timeout=120,
        check=False,
    )


def test_quick_options_missing_and_failing_scripts(tmp_path: Path) -> None:
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "core", 'QUICK_ARGS = ("--samples", "60")\nREPORT_ARGS = ("--markdown",)')
    fake(scripts, "eval", 'QUICK_ARGS: tuple[str, ...] = ("--frames", "600", "--repeats", "3")')
    fake(scripts, "cache", 'QUICK_ARGS = ("--num-samples", "1000")', code=3)
    fake(scripts, "zeta")  # not a known name: still run, after the known ones
    out = tmp_path / "docs" / "bench.md"
    none = tmp_path / "no_scale_results.md"
    done = run_bench_all("--scripts-dir", scripts, "--out", out, "--scale-results", none)
    assert done.returncode == 1, done.stderr
    assert "1 failed (cache)" in done.stdout
    assert "2 missing (av2, nuscenes)" in done.stdout
    text = out.read_text()
    # Machine section first, with what the numbers depend on.
    assert text.index("## Machine") < text.index("## core")
    for key in (
        "| CPU |",
        "| cores |",
        "| memory |",
        "| Python | 3.",
        "| numpy | 2.",
        "| shapely |",
    ):
        assert key in text
    # The declared quick arguments, then the report arguments.
    assert "| args | --samples 60 --markdown |" in text
    assert "| args | --frames 600 --repeats 3 |" in text
    # Tables stay Markdown; plain-text lines go in a code block, columns kept.
    assert "|---|---|\n| args |" in text
    assert "```text\nplain   aligned   report\n```" in text
    zeta = text.split("## zeta")[1]
    assert "| args |  |" in zeta and "declares no QUICK_ARGS: ran at its defaults" in zeta
    assert "Not present in this checkout" in text.split("## av2")[1].split("##")[0]
    failed = text.split("## cache")[1].split("##")[0]
    assert "**Failed** with exit code 3" in failed and "boom in" in failed
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    order = [h.split()[1] for h in headings]
    assert order == ["Machine", "core", "cache", "av2", "nuscenes", "eval", "zeta"]


def test_full_and_only(tmp_path: Path) -> None:
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "core", 'QUICK_ARGS = ("--quick",)\nREPORT_ARGS = ("--markdown",)')
    fake(scripts, "eval", 'QUICK_ARGS = ("--frames", "9")')
    out = tmp_path / "b.md"
    done = run_bench_all("--scripts-dir", scripts, "--out", out, "--full", "--only", "core")
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "| args | --markdown |" in text  # full: the script's defaults
    assert "## eval" not in text and "## av2" not in text
    bad = run_bench_all("--scripts-dir", scripts, "--out", out, "--only", "nope")
    assert bad.returncode == 2 and "unknown benchmark" in bad.stderr


@pytest.mark.slow
def test_runs_the_real_core_benchmark(tmp_path: Path) -> None:
    out = tmp_path / "b.md"
    done = run_bench_all("--out", out, "--only", "core")
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "--samples 60 --repeats 3" in text
    assert "| resample (ours, vectorized) |" in text


def test_every_bench_script_declares_quick_args_and_exposes_main() -> None:
    for script in sorted((REPO_ROOT / "scripts").glob("bench_*.py")):
        if script.name == "bench_all.py":
            continue
        text = script.read_text(encoding="utf-8")
        assert "QUICK_ARGS" in text and "def main(argv" in text, script.name
        assert "from benchlib import" in text or "import benchlib" in text, script.name


def test_medians_of_wall_and_cpu_time_and_the_last_result() -> None:
    calls = []

    def work() -> int:
        calls.append(1)
        return len(calls)

    timing = benchlib.medians(work, 3)
    assert timing.result == 3 and len(timing.walls) == len(timing.cpus) == 3
    assert timing.wall == sorted(timing.walls)[1] and timing.cpu == sorted(timing.cpus)[1]
    with pytest.raises(ValueError, match="repeats"):
        benchlib.medians(work, 0)


def test_quick_expands_to_the_quick_args_and_later_options_win() -> None:
    quick = ("--samples", "60", "--repeats", "3")
    parser = benchlib.bench_parser("Bench something.\n\nMore.", quick)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    assert parser.description == "Bench something."
    args = benchlib.parse_args(parser, [], quick)
    assert (args.samples, args.repeats) == (300, 5)
    args = benchlib.parse_args(parser, ["--quick", "--repeats", "1"], quick)
    assert (args.samples, args.repeats) == (60, 1)


def test_the_recorded_full_scale_results_are_quoted_at_the_end(tmp_path: Path) -> None:
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "core", 'QUICK_ARGS = ("--samples", "60")')
    results = tmp_path / "scale_results.md"
    results.write_text("# Full size\n\n| dataset | wall s |\n|---|---:|\n| av2 | 343.5 |\n")
    out = tmp_path / "bench.md"
    done = run_bench_all(
        "--scripts-dir", scripts, "--out", out, "--only", "core", "--scale-results", results
    )
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    section = text.split("## Full scale, recorded")[1]
    assert text.index("## core") < text.index("## Full scale, recorded")
    assert "not re-run by this script" in section.splitlines()[0]
    assert "### Full size" in section and "| av2 | 343.5 |" in section
    missing = tmp_path / "absent.md"
    done = run_bench_all(
        "--scripts-dir", scripts, "--out", out, "--only", "core", "--scale-results", missing
    )
    assert done.returncode == 0, done.stderr
    assert "Full scale, recorded" not in out.read_text()
