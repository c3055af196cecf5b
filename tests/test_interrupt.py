"""Ctrl-C during a conversion (a real SIGINT to the process group, as a terminal sends it):
one line saying what was written and "rerun to resume", exit 130, no traceback, no worker
process left behind (local pool and Ray), the listed shards valid, and a rerun completes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mapdata.cache.manifest import MANIFEST_NAME
from mapdata.cache.reader import MapCache
from mapdata.cache.verify import verify_cache
from tests.conftest import REPO_ROOT

pytestmark = pytest.mark.slow

# What prepare_* do after parsing: convert_to_cache, print the summary line, exit with its code.
DRIVER = """
import argparse, sys
from mapdata.cli.common import convert_to_cache
from tests.fakes import CONFIG, FakeConverter, FakeTask

out, executor, sleep = sys.argv[1], sys.argv[2], float(sys.argv[3])
args = argparse.Namespace(out=out, split="val", overwrite=False, shard_size=2, workers=2,
                          limit=None, executor=executor, ray_address=None)
tasks = [FakeTask(f"s{k}", 4, sleep=sleep) for k in range(8)]
summary = convert_to_cache(args, CONFIG, FakeConverter(), tasks)
print(f"fake: {summary.line()}")
sys.exit(summary.exit_code)
"""
SAMPLES = 8 * 3  # 8 tasks of 4 frames, frame 1 discarded


def run_driver(out: Path, executor: str, sleep: float) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    env.pop("RAY_ADDRESS", None)  # the driver starts (and must stop) its own local Ray
    return subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(out), executor, str(sleep)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def descendants(pid: int) -> set[int]:
    """Every live process below `pid` (from /proc: parent ids)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry.name))
    found: set[int] = set()
    stack = [pid]
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in found:
                found.add(child)
                stack.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def listed_samples(out: Path) -> int:
    try:
        return json.loads((out / MANIFEST_NAME).read_text())["num_samples"]
    except (OSError, ValueError, KeyError):
        return 0


@pytest.mark.parametrize("executor", ["local", pytest.param("ray", marks=pytest.mark.ray)])
def test_ctrl_c_stops_cleanly_and_a_rerun_completes(tmp_path: Path, executor: str) -> None:
    if executor == "ray":
        pytest.importorskip("ray", reason="ray is not installed (pip install 'mapdata[ray]')")
    out = tmp_path / "cache"
    driver = run_driver(out, executor, sleep=0.4)
    deadline = time.monotonic() + 120
    try:
        while listed_samples(out) < 2:  # a first shard is listed; tasks are still running
            assert driver.poll() is None, driver.communicate()
            assert time.monotonic() < deadline, "the driver listed no shard"
            time.sleep(0.1)
        workers = descendants(driver.pid)
        assert workers, "the conversion runs in worker processes"
        os.killpg(driver.pid, signal.SIGINT)
        stdout, stderr = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.wait()
    assert driver.returncode == 130, stderr[-3000:]
    assert "Traceback" not in stderr, stderr[-3000:]
    (line,) = [text for text in stdout.splitlines() if text.startswith("fake: ")]
    assert line.startswith("fake: interrupted: wrote ") and "rerun to resume" in line
    grace = time.monotonic() + 15
    while any(alive(pid) for pid in workers) and time.monotonic() < grace:
        time.sleep(0.2)
    assert not [pid for pid in workers if alive(pid)], "worker processes outlived the run"
    written = listed_samples(out)
    assert 2 <= written < SAMPLES
    assert verify_cache(out).ok
    rerun = run_driver(out, executor, sleep=0.0)
    stdout, stderr = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, stderr[-3000:]
    assert f"({written} already cached)" in stdout
    assert verify_cache(out).ok
    assert len(MapCache(out)) == SAMPLES
    assert sorted(MapCache(out).sample_ids) == sorted(
        f"s{k}/{t:03d}" for k in range(8) for t in (0, 2, 3)
    )
