"""The fake conversion tasks, converter and sink every runner test uses (local, Ray, shards).

Importable by Ray workers (they unpickle FakeConverter), so it lives beside the tests as a
plain module of the `tests` package, not in a test module.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from mapdata.errors import InputError
from mapdata.run import Result
from mapdata.sample import make_sample
from mapdata.types import Discard, GTConfig, MapClass, MapInstance, MapSample

CONFIG = GTConfig()


@dataclass(frozen=True)
class FakeTask:
    """A scene of `frames` frames (frame 1 discarded as missing_camera).

    `fail`: "input" raises bad input, "bug" an unexpected error, "die" kills the worker
    process on every attempt. `kill_marker`: on the first attempt only, the worker dies
    (os._exit) as soon as the shard `watch` appears (after writing a shard, before returning).
    `gate`: block until that file exists. `sleep`: seconds per frame (a task still running when
    a signal comes). `id_prefix`: sample ids as if from another scene (a converter bug).
    """

    scene_id: str
    frames: int
    fail: str = ""
    kill_marker: str = ""
    watch: str = ""
    gate: str = ""
    sleep: float = 0.0
    id_prefix: str = ""
    dataset: str = "fake"


def _die_when_published(shard: Path, marker: Path) -> None:
    deadline = time.monotonic() + 60
    while not shard.exists() and time.monotonic() < deadline:
        time.sleep(0.0005)
    marker.write_text("killed")
    os._exit(1)


def _wait_for_gate(gate: Path) -> None:
    deadline = time.monotonic() + 30
    while not gate.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"gate {gate} never opened")
        time.sleep(0.05)


def _misbehave(task: FakeTask) -> None:
    if task.fail == "input":
        raise InputError(f"/data/{task.scene_id}/map.json", task.scene_id, "malformed JSON")
    if task.fail == "bug":
        raise RuntimeError("boom")
    if task.fail == "die":
        os._exit(1)
    if task.gate:
        _wait_for_gate(Path(task.gate))
    if task.kill_marker:
        marker = Path(task.kill_marker)
        try:
            marker.touch(exist_ok=False)
        except FileExistsError:
            return  # a retry: behave
        watched = marker.parent / task.watch
        threading.Thread(target=_die_when_published, args=(watched, marker)).start()


def fake_sample(task: FakeTask, t: int) -> MapSample:
    """Frame `t` of `task`: a few instances that differ per frame and per scene."""
    offset = float(sum(map(ord, task.scene_id)) % 7)
    lines = [
        MapInstance(MapClass.DIVIDER, np.array([[-20.0, t - 5.0], [20.0, offset - t]])),
        MapInstance(
            MapClass.PED_CROSSING,
            np.array([[0, 0], [4, 0], [4, 3 + t % 4], [0, 3], [0, 0]], dtype=float),
            closed=True,
        ),
        MapInstance(MapClass.BOUNDARY, np.array([[-30.0, 14.0], [offset, 2.0], [30.0, 9]])),
    ]
    return make_sample(
        sample_id=f"{task.id_prefix or task.scene_id}/{t:03d}",
        dataset=task.dataset,
        split="val",
        scene_id=task.scene_id,
        location="nowhere",
        timestamp_ns=1_000_000 * t + 7,
        ego2global=np.eye(4) + t,
        lidar2ego=None,
        cameras=[],
        instances=lines[: 1 + t % 3],
        config=CONFIG,
    )


# Set by FakeConverter.worker_init in each worker process, as a converter keeps its devkit.
WORKER_STATE: dict[str, str] = {}


@dataclass(frozen=True)
class FakeConverter:
    """The TaskConverter of FakeTasks. With `init_log`, worker_init appends its pid to that
    file and convert_task refuses to run in a process where worker_init did not run."""

    name: ClassVar[str] = "fake"  # the manifest's dataset (mapdata.cli.common.CacheConverter)
    init_log: str = ""

    def versions(self) -> dict[str, str]:
        return {}

    def source_options(self) -> dict[str, str | int | float | bool]:
        return {}

    def worker_init(self) -> None:
        if self.init_log:
            WORKER_STATE["init_log"] = self.init_log
            with open(self.init_log, "a", encoding="utf-8") as log:
                log.write(f"{os.getpid()}\n")

    def convert_task(self, task: FakeTask, skip_ids: frozenset[str]) -> list[Result]:
        if self.init_log and WORKER_STATE.get("init_log") != self.init_log:
            raise RuntimeError("worker_init did not run in this worker process")
        _misbehave(task)
        out: list[Result] = []
        for t in range(task.frames):
            sample_id = f"{task.id_prefix or task.scene_id}/{t:03d}"
            if sample_id in skip_ids:
                continue
            if t == 1:
                out.append(Discard(sample_id, "missing_camera"))
                continue
            if task.sleep:
                time.sleep(task.sleep)
            out.append(fake_sample(task, t))
        return out


def expected_samples(tasks: list[FakeTask]) -> list[MapSample]:
    """What a run of `tasks` writes: the samples of the tasks that do not fail on bad input,
    sorted by (scene_id, timestamp_ns)."""
    plain = [FakeTask(t.scene_id, t.frames, t.fail) for t in tasks if t.fail != "input"]
    converter = FakeConverter()
    samples = [
        r for t in plain for r in converter.convert_task(t, frozenset()) if isinstance(r, MapSample)
    ]
    return sorted(samples, key=lambda s: (s.scene_id, s.timestamp_ns))


class ListSink:
    """A SampleSink that keeps what it is given, with optional ids already 'cached'."""

    def __init__(self, done: dict[str, frozenset[str]] | None = None) -> None:
        self.done = done or {}
        self.samples: list[MapSample] = []
        self.discards: list[Discard] = []

    def done_ids_for_scene(self, scene_id: str) -> frozenset[str]:
        return self.done.get(scene_id, frozenset())

    def add(self, sample: MapSample) -> None:
        self.samples.append(sample)

    def discard(self, discard: Discard) -> None:
        self.discards.append(discard)
