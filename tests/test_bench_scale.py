"""scripts/bench_scale.py: the process-tree monitor sees a child's peak memory and CPU, the
roles of a run's processes, and how the commands of one run are folded together."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from fractions import Fraction
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import REPO_ROOT


def _load() -> ModuleType:
    sys.path.insert(0, str(REPO_ROOT / "scripts"))  # bench_scale imports benchlib
    spec = importlib.util.spec_from_file_location(
        "bench_scale", REPO_ROOT / "scripts" / "bench_scale.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


bench = _load()

# A driver that spawns one worker process holding ~200 MB for a moment, then burns CPU.
TREE = """
import subprocess, sys
code = "b = bytearray(200 * 2**20); import time; time.sleep(1.0)"
subprocess.run([sys.executable, "-c", "import multiprocessing; " + code], check=True)
total = 0
for i in range(3_000_000):
    total += i
"""


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads /proc (Linux)")
def test_the_monitor_sees_each_process_peak_memory_and_cpu() -> None:
    process = subprocess.Popen([sys.executable, "-c", TREE])
    with bench.TreeMonitor(process.pid) as monitor:
        process.wait()
    assert process.returncode == 0
    roles = sorted(p.role for p in monitor.procs.values())
    assert roles == ["driver", "worker"]
    (worker,) = [p for p in monitor.procs.values() if p.role == "worker"]
    (driver,) = [p for p in monitor.procs.values() if p.role == "driver"]
    assert worker.peak_rss_mb >= 200 > driver.peak_rss_mb
    assert driver.cpu_s > 0


def test_roles_of_pool_ray_and_service_processes() -> None:
    assert bench._role("python -m mapdata.cli.prepare_av2 ...", True) == "driver"
    assert bench._role("python -c from multiprocessing.spawn import spawn_main", False) == "worker"
    assert bench._role("ray::run_shard_job", False) == "worker"
    assert (
        bench._role("python -B -c from multiprocessing.resource_tracker import main", False) is None
    )
    assert bench._role("/venv/lib/ray/core/src/ray/raylet/raylet --node", False) == "ray"


def test_the_commands_of_one_run_are_folded_together() -> None:
    run = bench.Run("nuscenes", "1/16", "local2")
    train = [
        bench.Proc("driver", 400, 10),
        bench.Proc("worker", 300, 20),
        bench.Proc("worker", 350, 21),
    ]
    val = [bench.Proc("driver", 450, 3), bench.Proc("worker", 320, 5)]
    bench._add_memory(run, train)
    bench._add_memory(run, val)
    assert run.driver_peak_mb == 450 and run.worker_peak_mb == [350, 300]
    assert run.cpu_s == 59 and run.driver_cpu_s == 13 and sum(run.worker_cpu_s) == 46
    table = bench.markdown([run])
    assert table.count("\n") == 3 and "| nuscenes | 1/16 |" in table and "350, 300" in table


def test_a_plan_lists_runs_in_order_and_refuses_unknown_names() -> None:
    plan = bench._plan("nuscenes:1:local1, av2:1/4:ray2")
    assert plan == [("nuscenes", Fraction(1), "local1"), ("av2", Fraction(1, 4), "ray2")]
    for bad in ("nuscenes:1", "waymo:1:local1", "av2:1:local3"):
        with pytest.raises(Exception, match="DATASET:SIZE:CONFIG"):
            bench._plan(bad)
