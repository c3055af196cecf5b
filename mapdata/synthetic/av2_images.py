"""Rendered ring-camera images of the synthetic AV2 writer (`SyntheticAv2Log(images=...)`).

Every `sensors/cameras/<camera>/<timestamp_ns>.jpg` the writer lays out is rendered from the
log's own map archive (drivable areas, lane boundaries by mark type, crossings) on the plane
fitted to the archive's 3D points, through the written calibration feathers, with the ego pose
of `city_SE3_egovehicle.feather` at the image's own timestamp (the row at that time, or the
rows around it interpolated: translation linearly, rotation by slerp).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.feather as feather
import shapely
from scipy.spatial.transform import Rotation, Slerp

from mapdata.synthetic.camera_render import (
    CameraRenderer,
    GroundPlane,
    ImageSettings,
    encode_jpeg,
)
from mapdata.synthetic.world_paint import (
    WHITE_PAINT,
    YELLOW_PAINT,
    GroundPainter,
    Marking,
    RoadWorld,
    double_marking,
)

# Seed stream of the rendering, apart from the writer's own generator.
_RENDER_STREAM = 5
# The demo's images: 410 x 310 (portrait 310 x 410), 0.2 of the native size (docs/av2.md).
DEFAULT_IMAGES = ImageSettings(scale=0.2)
# The dashes of each line of a mark type, by the type's name without its colour.
_MARK_STYLES = {
    "SOLID": (False,),
    "DASHED": (True,),
    "DOUBLE_SOLID": (False, False),
    "DOUBLE_DASH": (True, True),
    "DASH_SOLID": (True, False),
    "SOLID_DASH": (False, True),
}


def _xyz(points: list[dict[str, float]]) -> np.ndarray:
    return np.array([[p["x"], p["y"], p["z"]] for p in points], float)


def lane_markings(points: np.ndarray, mark_type: str) -> list[Marking]:
    """The painted lines of one lane boundary of AV2 mark type `mark_type` (none for NONE and
    UNKNOWN; blue is painted white)."""
    style, _, colour_name = mark_type.rpartition("_")
    if style not in _MARK_STYLES:
        return []
    colour = YELLOW_PAINT if colour_name == "YELLOW" else WHITE_PAINT
    dashes = _MARK_STYLES[style]
    if len(dashes) == 1:
        return [Marking(points, colour, dashes[0])]
    return double_marking(points, colour, dashes)


def road_world(archive: dict[str, Any]) -> RoadWorld:
    """What the archive says is on the ground: drivable areas, marked lane boundaries (each
    once, though neighbouring segments share them), pedestrian crossings."""
    markings: list[Marking] = []
    painted: set[tuple[bytes, str]] = set()
    for segment in archive["lane_segments"].values():
        for side in ("left", "right"):
            points = _xyz(segment[f"{side}_lane_boundary"])[:, :2]
            key = (points.tobytes(), segment[f"{side}_lane_mark_type"])
            if key not in painted:
                painted.add(key)
                markings += lane_markings(points, key[1])
    crossings = []
    for crossing in archive["pedestrian_crossings"].values():
        edge1, edge2 = _xyz(crossing["edge1"])[:, :2], _xyz(crossing["edge2"])[:, :2]
        crossings.append(np.concatenate([edge1, edge2[::-1]]))
    drivable = [
        shapely.make_valid(shapely.Polygon(_xyz(area["area_boundary"])[:, :2]))
        for area in archive["drivable_areas"].values()
    ]
    return RoadWorld(drivable=drivable, markings=markings, crossings=crossings)


def ground_plane(archive: dict[str, Any]) -> GroundPlane:
    """The least-squares plane through every 3D point of the archive, its normal up."""
    groups = [a["area_boundary"] for a in archive["drivable_areas"].values()]
    for segment in archive["lane_segments"].values():
        groups += [segment["left_lane_boundary"], segment["right_lane_boundary"]]
    groups += [c[e] for c in archive["pedestrian_crossings"].values() for e in ("edge1", "edge2")]
    points = np.concatenate([_xyz(g) for g in groups])
    centre = points.mean(axis=0)
    design = np.column_stack([points[:, :2] - centre[:2], np.ones(len(points))])
    (a, b, _), *_ = np.linalg.lstsq(design, points[:, 2] - centre[2], rcond=None)
    normal = np.array([-a, -b, 1.0]) / np.linalg.norm([a, b, 1.0])
    return GroundPlane(normal=normal, offset=float(normal @ centre))


def poses_at(log_dir: Path, timestamps_ns: np.ndarray) -> np.ndarray:
    """City-from-ego [N, 4, 4] at `timestamps_ns` from `city_SE3_egovehicle.feather`: the row
    at that time where there is one, else interpolated between the rows around it."""
    table = feather.read_table(log_dir / "city_SE3_egovehicle.feather").to_pydict()
    stamps = np.asarray(table["timestamp_ns"], np.int64)
    order = np.argsort(stamps)
    stamps = stamps[order]
    quats = np.column_stack([np.asarray(table[k])[order] for k in ("qx", "qy", "qz", "qw")])
    xyz = np.column_stack([np.asarray(table[k])[order] for k in ("tx_m", "ty_m", "tz_m")])
    query = np.clip(np.asarray(timestamps_ns, np.int64), stamps[0], stamps[-1])
    # Interpolate in int64 offsets from the first pose (float64 nanoseconds since 1980 lose
    # precision); a query equal to a row gets that row exactly.
    offsets = (stamps - stamps[0]).astype(float)
    times = (query - stamps[0]).astype(float)
    rotations = Slerp(offsets, Rotation.from_quat(quats))(times).as_matrix()
    exact = np.searchsorted(stamps, query)
    hit = (exact < len(stamps)) & (stamps[np.minimum(exact, len(stamps) - 1)] == query)
    rotations[hit] = Rotation.from_quat(quats[exact[hit]]).as_matrix()
    result = np.tile(np.eye(4), (len(query), 1, 1))
    result[:, :3, :3] = rotations
    result[:, :3, 3] = np.column_stack([np.interp(times, offsets, xyz[:, k]) for k in range(3)])
    result[hit, :3, 3] = xyz[exact[hit]]
    return result


def _calibration(log_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray, int, int]]:
    """Camera name -> (ego-from-camera 4 x 4, intrinsics 3 x 3, width, height)."""
    extrinsics = feather.read_table(
        log_dir / "calibration" / "egovehicle_SE3_sensor.feather"
    ).to_pylist()
    intrinsics = feather.read_table(log_dir / "calibration" / "intrinsics.feather").to_pylist()
    ego_from = {}
    for row in extrinsics:
        matrix = np.eye(4)
        matrix[:3, :3] = Rotation.from_quat(
            [row["qx"], row["qy"], row["qz"], row["qw"]]
        ).as_matrix()
        matrix[:3, 3] = [row["tx_m"], row["ty_m"], row["tz_m"]]
        ego_from[row["sensor_name"]] = matrix
    result = {}
    for row in intrinsics:
        k = np.array([[row["fx_px"], 0, row["cx_px"]], [0, row["fy_px"], row["cy_px"]], [0, 0, 1]])
        name = row["sensor_name"]
        result[name] = (ego_from[name], k, int(row["width_px"]), int(row["height_px"]))
    return result


def write_camera_images(
    log_dir: Path, archive: dict[str, Any], settings: ImageSettings, seed: int
) -> int:
    """Render every image file under `log_dir/sensors/cameras` in place; returns how many."""
    calibration_dir = log_dir / "calibration"
    if not (calibration_dir / "intrinsics.feather").is_file():
        raise ValueError(f"{log_dir}: rendering camera images needs the calibration feathers")
    calibration = _calibration(log_dir)
    images = sorted(
        (int(path.stem), path.parent.name, path)
        for path in (log_dir / "sensors" / "cameras").glob("*/*.jpg")
    )
    if not images:
        return 0
    camera_index = {name: i for i, name in enumerate(sorted(calibration))}
    poses = poses_at(log_dir, np.array([stamp for stamp, _, _ in images], np.int64))
    renderer = CameraRenderer(GroundPainter(road_world(archive), seed), ground_plane(archive), seed)
    for (stamp, camera, path), city_from_ego in zip(images, poses, strict=True):
        ego_from_camera, intrinsics, width, height = calibration[camera]
        frame_rng = np.random.default_rng([seed, _RENDER_STREAM, camera_index[camera], stamp])
        image = renderer.render(
            intrinsics, city_from_ego @ ego_from_camera, width, height, settings, frame_rng
        )
        path.write_bytes(encode_jpeg(image, settings.jpeg_quality))
    return len(images)
