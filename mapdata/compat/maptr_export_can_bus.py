"""The `can_bus` of the nuScenes info pickle, from the CAN bus expansion's pose messages.

The baseline's `_get_can_bus_info` reads `NuScenesCanBus.get_messages(scene, "pose")` and walks
the messages until the first one later than the sample (`utime > timestamp`): `pos` (3) and
`orientation` (4) come from the last message at or before the sample (the first message when
none is), the message's remaining values, `accel`, `rotation_rate`, `vel` in the file's key
order (9), from the message the walk stopped at (the first one after the sample; the last
message when none is after), then two zeros: 18 float64. A scene without CAN bus data (no
expansion, no pose file, or a scene the devkit lists as having none) gets 18 zeros there;
`CanBus.absent` counts those samples for the export's warning.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mapdata.errors import InputError

CAN_BUS_SIZE = 18
CAN_BUS_FOLDER = "can_bus"  # the devkit reads DATAROOT/can_bus
_SCENE_NAME = re.compile(r"^scene-\d{4}$")  # the names the devkit accepts


@dataclass(frozen=True)
class CanBus:
    """Per cache row its 18-vector; the samples (and scenes) that had no CAN bus data."""

    vectors: np.ndarray  # float64 [B, 18]
    absent: int
    absent_scenes: tuple[str, ...]


def _vector(messages: list[Any], timestamp_us: int, path: Path, sample_id: str) -> np.ndarray:
    """The baseline's 18 values for one sample from its scene's pose messages."""
    last, stop = messages[0], messages[-1]
    for message in messages:
        if message["utime"] > timestamp_us:
            stop = message
            break
        last = message
    try:
        values = [*last["pos"], *last["orientation"]]
        for key in last:
            if key not in ("utime", "pos", "orientation"):
                values.extend(stop[key])
        vector = np.array([*values, 0.0, 0.0], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(path, sample_id, f"malformed pose message: {error!r}") from error
    if vector.shape != (CAN_BUS_SIZE,) or not np.isfinite(vector).all():
        raise InputError(
            path, sample_id, f"the pose message gives {vector.size} values, not 18 finite ones"
        )
    return vector


def _scene_messages(bus: Any, folder: Path, scene: str) -> tuple[Path, list[Any] | None]:
    """The scene's pose messages, or None where the baseline gets no CAN bus data."""
    path = folder / f"{scene}_pose.json"
    if not _SCENE_NAME.match(scene) or int(scene[-4:]) in bus.can_blacklist:
        return path, None
    if not path.is_file():
        return path, None
    try:
        messages = bus.get_messages(scene, "pose", print_warnings=False)
    except (OSError, ValueError) as error:
        raise InputError(path, scene, f"unreadable CAN bus file: {error}") from error
    if not isinstance(messages, list) or not messages:
        raise InputError(path, scene, "no pose messages (a non-empty JSON list expected)")
    if not all(isinstance(m, dict) and isinstance(m.get("utime"), int) for m in messages):
        raise InputError(path, scene, "a pose message without an integer 'utime'")
    return path, messages


def can_bus_vectors(
    folder: Path, scenes: list[str], timestamps_us: list[int], sample_ids: list[str]
) -> CanBus:
    """Per row, the baseline's can_bus for sample `sample_ids[b]` of scene `scenes[b]` at
    `timestamps_us[b]`, from the CAN bus expansion `folder` (zeros where it has none)."""
    vectors = np.zeros((len(scenes), CAN_BUS_SIZE))
    if not folder.is_dir():
        return CanBus(vectors, len(scenes), tuple(sorted(set(scenes))))
    from nuscenes.can_bus.can_bus_api import NuScenesCanBus  # matplotlib: only when used

    if folder.name != CAN_BUS_FOLDER:
        raise InputError(
            folder, None, f"the devkit reads the expansion from a folder named {CAN_BUS_FOLDER!r}"
        )
    bus = NuScenesCanBus(dataroot=str(folder.parent))
    loaded: dict[str, tuple[Path, list[Any] | None]] = {}
    absent_rows, absent_scenes = 0, set()
    for b, scene in enumerate(scenes):
        if scene not in loaded:
            loaded[scene] = _scene_messages(bus, folder, scene)
        path, messages = loaded[scene]
        if messages is None:
            absent_rows += 1
            absent_scenes.add(scene)
            continue
        vectors[b] = _vector(messages, timestamps_us[b], path, sample_ids[b])
    return CanBus(vectors, absent_rows, tuple(sorted(absent_scenes)))
