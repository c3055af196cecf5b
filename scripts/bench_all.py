"""Run every `scripts/bench_*.py` benchmark and collect their tables in one Markdown file.

Each script runs as a subprocess (with this repository on PYTHONPATH) with the arguments it
declares (scripts/benchlib.py): its `QUICK_ARGS` by default (`--full` keeps each script's own
defaults) and its `REPORT_ARGS` always, both read from the script's source without running it.
A script that declares no QUICK_ARGS runs at its defaults, with a note. A script that is missing
is reported and skipped; one that fails is reported with the end of its stderr, and the run
exits 1. The file starts with the machine the numbers came from and ends with the recorded
full-size results of `scripts/bench_scale.py` (`docs/scale_results.md`), quoted, not re-run.

    python scripts/bench_all.py [--out docs/benchmarks.md] [--full] [--only core eval ...]
"""

from __future__ import annotations

import argparse
import ast
import datetime as dt
import importlib.metadata
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent
# The project's benchmarks in the order they appear; any other bench_*.py found follows.
KNOWN = ("core", "cache", "av2", "nuscenes", "eval")
DECLARATIONS = ("QUICK_ARGS", "REPORT_ARGS")
PACKAGES = ("numpy", "shapely", "torch", "pyarrow", "opencv-python-headless", "scipy")
STDERR_TAIL = 20  # lines of a failed script's stderr quoted in the report


@dataclass(frozen=True)
class Outcome:
    name: str
    script: Path
    command: list[str]  # as run (script path relative to the repository when inside it)
    returncode: int | None  # None: missing (not run)
    seconds: float
    stdout: str
    stderr: str
    note: str = ""


def declared_args(script: Path) -> dict[str, tuple[str, ...]]:
    """The script's module-level literal `QUICK_ARGS` and `REPORT_ARGS` (benchlib's
    convention), read with ast: a benchmark is not imported (nor run) to learn them."""
    tree = ast.parse(script.read_text(encoding="utf-8"), str(script))
    found: dict[str, tuple[str, ...]] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            targets, value = [node.target], node.value
        else:
            continue
        for target in targets:
            if isinstance(target, ast.Name) and target.id in DECLARATIONS:
                found[target.id] = tuple(str(v) for v in ast.literal_eval(value))
    return found


def script_args(script: Path, full: bool) -> tuple[list[str], str]:
    """Arguments for a quick (or, with `full`, a default-sized) run of a script, and a note
    for the report when the script declares no quick arguments."""
    declared = declared_args(script)
    quick = declared.get("QUICK_ARGS")
    args = [] if full or quick is None else list(quick)
    note = "" if full or quick is not None else "declares no QUICK_ARGS: ran at its defaults"
    return [*args, *declared.get("REPORT_ARGS", ())], note


def script_env() -> dict[str, str]:
    """This environment with the repository first on PYTHONPATH (mapdata need not be
    installed)."""
    existing = os.environ.get("PYTHONPATH")
    path = str(ROOT) if not existing else os.pathsep.join([str(ROOT), existing])
    return {**os.environ, "PYTHONPATH": path}


def shown(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def run_script(name: str, script: Path, full: bool, timeout: float) -> Outcome:
    env = script_env()
    args, args_note = script_args(script, full)
    command = [sys.executable, str(script), *args]
    start = time.perf_counter()
    # Output goes to files, not pipes: daemons a script starts (Ray's) inherit its descriptors
    # and would hold a pipe open after the script itself has exited.
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        process = subprocess.Popen(command, stdout=out, stderr=err, env=env)
        try:
            returncode = process.wait(timeout=timeout)
            note = ""
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            returncode, note = 124, f"\n(killed after the {timeout:.0f} s timeout)"
        out.seek(0)
        err.seek(0)
        stdout, stderr = _text(out.read()), _text(err.read()) + note
    seconds = time.perf_counter() - start
    shown_command = ["python", shown(script), *args]
    return Outcome(name, script, shown_command, returncode, seconds, stdout, stderr, args_note)


def _text(output: bytes | str | None) -> str:
    if output is None:
        return ""
    return output.decode(errors="replace") if isinstance(output, bytes) else output


def discover(scripts_dir: Path, only: list[str] | None) -> list[tuple[str, Path]]:
    """(name, path) of the benchmarks to run: the known ones (present or not), then others."""
    found = sorted(p.stem.removeprefix("bench_") for p in scripts_dir.glob("bench_*.py"))
    names = [*KNOWN, *(name for name in found if name not in KNOWN and name != "all")]
    if only:
        unknown = [name for name in only if name not in names]
        if unknown:
            raise ValueError(f"unknown benchmark(s) {unknown}; known: {names}")
        names = [name for name in names if name in only]
    return [(name, scripts_dir / f"bench_{name}.py") for name in names]


def machine() -> list[tuple[str, str]]:
    """What the numbers depend on: CPU, cores, memory, OS, Python and library versions."""
    rows = [
        ("CPU", _cpu_model()),
        ("cores", f"{os.cpu_count()} ({len(os.sched_getaffinity(0))} usable by this process)"),
        ("memory", _memory()),
        ("OS", platform.platform()),
        ("Python", platform.python_version()),
    ]
    for package in PACKAGES:
        try:
            rows.append((package, importlib.metadata.version(package)))
        except importlib.metadata.PackageNotFoundError:
            rows.append((package, "not installed"))
    rows.append(("date", dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")))
    return rows


def _cpu_model() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def _memory() -> str:
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemTotal:"):
                return f"{int(line.split()[1]) / 2**20:.1f} GiB"
    return "unknown"


def as_markdown(output: str) -> list[str]:
    """A script's stdout as Markdown: table rows (lines starting with '|') as they are, every
    other run of lines in a text code block, so aligned plain-text reports keep their columns."""
    blocks: list[tuple[bool, list[str]]] = []
    for line in output.strip().splitlines():
        is_table = line.lstrip().startswith("|")
        if not blocks or blocks[-1][0] != is_table:
            blocks.append((is_table, []))
        blocks[-1][1].append(line)
    lines: list[str] = []
    for is_table, block in blocks:
        text = "\n".join(block).strip("\n")
        if not text.strip():
            continue
        lines += [text, ""] if is_table else ["```text", text, "```", ""]
    return lines


def full_scale_section(results: Path) -> list[str]:
    """The recorded full-size results of `scripts/bench_scale.py` (a Markdown file with their
    table, commands and plot, `docs/scale_results.md`), quoted as they are: those runs take most
    of an hour, so this script does not repeat them (its own `scale` section is the quick run)."""
    if not results.is_file():
        return []
    text = results.read_text(encoding="utf-8").strip()
    heading = f"## Full scale, recorded (`{shown(results)}`, not re-run by this script)"
    # The results file's own headings (from "#") go under this section's "##".
    body = [f"##{line}" if line.startswith("#") else line for line in text.splitlines()]
    return [heading, "", *body, ""]


def report(outcomes: list[Outcome], full: bool, scale_results: Path | None = None) -> str:
    """The Markdown file: how it was made, the machine, then each benchmark's output, then
    the recorded full-size results (`full_scale_section`)."""
    mode = "full (each script's defaults)" if full else "quick (smaller inputs; `--full` for more)"
    lines = [
        "# Benchmarks",
        "",
        f"Written by `python scripts/bench_all.py`, {mode}. Each section is the script's own "
        "output (medians over its repeats; baselines run in the same process on the same input).",
        "",
        "## Machine",
        "",
        "| | |",
        "|---|---|",
        *(f"| {key} | {value} |" for key, value in machine()),
        "",
    ]
    for outcome in outcomes:
        title = f"## {outcome.name} (`scripts/bench_{outcome.name}.py`)"
        if outcome.returncode is None:
            lines += [title, "", "Not present in this checkout: skipped.", ""]
            continue
        lines += [title, "", f"`{' '.join(outcome.command)}` — {outcome.seconds:.1f} s", ""]
        if outcome.note:
            lines += [f"Note: {outcome.note}.", ""]
        if outcome.returncode != 0:
            tail = "\n".join(outcome.stderr.strip().splitlines()[-STDERR_TAIL:])
            lines += [
                f"**Failed** with exit code {outcome.returncode}:",
                "",
                "```text",
                tail,
                "```",
                "",
            ]
        lines += as_markdown(outcome.stdout)
    if scale_results is not None:
        lines += full_scale_section(scale_results)
    return "\n".join(lines).rstrip() + "\n"


def _counted(names: list[str], what: str) -> str:
    return f"{len(names)} {what}" + (f" ({', '.join(names)})" if names else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md")
    parser.add_argument("--full", action="store_true", help="the scripts' default sizes")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="e.g. core eval")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per script")
    parser.add_argument("--scripts-dir", type=Path, default=ROOT / "scripts")
    parser.add_argument(
        "--scale-results",
        type=Path,
        default=ROOT / "docs" / "scale_results.md",
        help="recorded full-size bench_scale results quoted at the end (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    try:
        benchmarks = discover(args.scripts_dir, args.only)
    except ValueError as error:
        parser.error(str(error))
    start = time.perf_counter()
    outcomes: list[Outcome] = []
    for name, script in tqdm(benchmarks, desc="benchmarks", unit="script", file=sys.stderr):
        if not script.is_file():
            tqdm.write(f"bench_all: {shown(script)} is missing: skipped", file=sys.stderr)
            outcomes.append(Outcome(name, script, [], None, 0.0, "", ""))
            continue
        outcome = run_script(name, script, args.full, args.timeout)
        if outcome.returncode != 0:
            tqdm.write(
                f"bench_all: {shown(script)} failed (exit {outcome.returncode})", file=sys.stderr
            )
        outcomes.append(outcome)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report(outcomes, args.full, args.scale_results), encoding="utf-8")
    ran = [o for o in outcomes if o.returncode is not None]
    failed = [o.name for o in ran if o.returncode != 0]
    missing = [o.name for o in outcomes if o.returncode is None]
    print(
        f"bench_all: {len(ran)} ran, {_counted(failed, 'failed')}, "
        f"{_counted(missing, 'missing')} -> {args.out} ({time.perf_counter() - start:.1f} s)"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
