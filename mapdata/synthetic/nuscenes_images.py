"""Rendered camera images of the synthetic nuScenes writer (`write_nuscenes(images=...)`).

Every camera sample_data record gets a JPEG at its `filename`, rendered from the same road
network the map expansion describes, through the record's own calibrated_sensor and the
ego_pose at the record's own timestamp: the chain the devkit projects with. The calibrations
and the records' width / height are scaled to the rendered size before the tables are written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import shapely
from scipy.spatial.transform import Rotation

from mapdata.synthetic.camera_render import (
    CameraRenderer,
    GroundPlane,
    ImageSettings,
    encode_jpeg,
    scaled_camera,
)
from mapdata.synthetic.nuscenes_roads import RoadNetwork
from mapdata.synthetic.world_paint import (
    WHITE_PAINT,
    YELLOW_PAINT,
    GroundPainter,
    Marking,
    RoadWorld,
    double_marking,
)

# Seed stream of the rendering, apart from the writer's token and scene streams.
_RENDER_STREAM = 5
# The demo's images: 640 x 360 (0.4 of 1600 x 900), about 30 KB each (docs/nuscenes.md).
DEFAULT_IMAGES = ImageSettings(scale=0.4)


def road_world(net: RoadNetwork, drivable: list[tuple[np.ndarray, list[np.ndarray]]]) -> RoadWorld:
    """What the map says is on the ground: the drivable area, a double yellow line on each
    road divider, dashed white lane dividers, and the ped crossings."""
    markings = [m for line in net.road_dividers for m in double_marking(line, YELLOW_PAINT)]
    markings += [Marking(line, WHITE_PAINT, dashed=True) for line in net.lane_dividers]
    return RoadWorld(
        drivable=[shapely.Polygon(exterior, holes) for exterior, holes in drivable],
        markings=markings,
        crossings=list(net.ped_crossings),
    )


def scale_camera_records(tables: dict[str, list[dict[str, Any]]], scale: float) -> None:
    """Camera intrinsics and sample_data width / height, in place, for images `scale` times
    the native size."""
    sizes: dict[str, tuple[int, int]] = {}
    for record in tables["sample_data"]:
        if record["fileformat"] == "jpg":
            sizes[record["calibrated_sensor_token"]] = (record["width"], record["height"])
    scaled: dict[str, tuple[int, int]] = {}
    for record in tables["calibrated_sensor"]:
        if record["token"] in sizes:
            width, height = sizes[record["token"]]
            intrinsics, new_width, new_height = scaled_camera(
                np.array(record["camera_intrinsic"]), width, height, scale
            )
            record["camera_intrinsic"] = intrinsics.tolist()
            scaled[record["token"]] = (new_width, new_height)
    for record in tables["sample_data"]:
        if record["fileformat"] == "jpg":
            record["width"], record["height"] = scaled[record["calibrated_sensor_token"]]


def _transform(record: dict[str, Any]) -> np.ndarray:
    """The 4 x 4 matrix of a nuScenes rotation ([w, x, y, z]) and translation record."""
    w, x, y, z = record["rotation"]
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    matrix[:3, 3] = record["translation"]
    return matrix


def write_camera_images(
    root: Path,
    tables: dict[str, list[dict[str, Any]]],
    worlds: dict[str, RoadWorld],
    settings: ImageSettings,
    seed: int,
) -> int:
    """Render and write every camera sample_data file under `root`; returns how many."""
    by_token = {
        name: {r["token"]: r for r in tables[name]}
        for name in ("ego_pose", "calibrated_sensor", "sample", "scene", "log")
    }
    renderers = {
        location: CameraRenderer(
            GroundPainter(world, seed), GroundPlane(np.array([0.0, 0.0, 1.0]), 0.0), seed
        )
        for location, world in worlds.items()
    }
    written = 0
    for index, record in enumerate(tables["sample_data"]):
        if record["fileformat"] != "jpg":
            continue
        sample = by_token["sample"][record["sample_token"]]
        log = by_token["log"][by_token["scene"][sample["scene_token"]]["log_token"]]
        calibration = by_token["calibrated_sensor"][record["calibrated_sensor_token"]]
        cam2world = _transform(by_token["ego_pose"][record["ego_pose_token"]]) @ _transform(
            calibration
        )
        image = renderers[log["location"]].render(
            np.array(calibration["camera_intrinsic"]),
            cam2world,
            record["width"],
            record["height"],
            settings,
            np.random.default_rng([seed, _RENDER_STREAM, index]),
        )
        path = root / record["filename"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(encode_jpeg(image, settings.jpeg_quality))
        written += 1
    return written
