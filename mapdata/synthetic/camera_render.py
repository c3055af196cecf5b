"""Camera images of a synthetic world: the painted ground plane seen through a pinhole camera's
own calibration, sky above the horizon, haze, and a per-frame exposure, tint and sensor noise.

The ground is a plane, so the image of the top-down patch (`world_paint`) is a homography: one
`cv2.warpPerspective` per image (inverse perspective, no loop over pixels); the smooth terms
(haze, sky, vignette) are computed on a coarse grid and resized. Undistorted pinhole images,
as the devkits project (av2's `PinholeCamera` ignores the distortion coefficients; nuScenes
images are rectified).
Same inputs and frame seed, same JPEG bytes (fixed quality, baseline, no optimisation).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mapdata.synthetic.world_paint import VIEW_RADIUS, GroundPainter

_SKY_HORIZON = np.array([226.0, 214.0, 200.0], np.float32)  # BGR, pale at the horizon
_SKY_ZENITH = np.array([196.0, 142.0, 92.0], np.float32)  # BGR, blue overhead
_HAZE_DISTANCE = 110.0  # m: 1/e distance of the aerial-perspective haze
_NOISE_MARGIN = 32  # pixels of the noise bank beyond the image, for per-frame offsets
_SKY_ZENITH_SPREAD = np.array([18.0, 14.0, 10.0], np.float32)  # per-frame change of the zenith
_COARSE = 8  # the smooth terms are computed on a grid this many times coarser


@dataclass(frozen=True)
class ImageSettings:
    """Rendered camera images: `scale` of the dataset's native image size (the intrinsics are
    written scaled to match), JPEG quality, and the sensor noise's standard deviation."""

    scale: float
    jpeg_quality: int = 88
    noise_sigma: float = 2.0

    def __post_init__(self) -> None:
        if not 0.05 <= self.scale <= 1.0:
            raise ValueError(f"image scale {self.scale} must be in [0.05, 1]")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"JPEG quality {self.jpeg_quality} must be in [1, 100]")


@dataclass(frozen=True)
class GroundPlane:
    """The plane `normal . X = offset` in world coordinates, `normal` a unit vector pointing up."""

    normal: np.ndarray
    offset: float


def scaled_camera(
    intrinsics: np.ndarray, width: int, height: int, scale: float
) -> tuple[np.ndarray, int, int]:
    """Intrinsics and size of a camera's image resized by `scale` (sizes rounded, the
    intrinsics scaled by the exact per-axis ratio, so they match the written size)."""
    new_width, new_height = max(1, round(width * scale)), max(1, round(height * scale))
    ratio = np.diag([new_width / width, new_height / height, 1.0])
    return ratio @ np.asarray(intrinsics, float), new_width, new_height


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG with fixed parameters: the same pixels give the same bytes."""
    params = [
        cv2.IMWRITE_JPEG_QUALITY,
        quality,
        cv2.IMWRITE_JPEG_OPTIMIZE,
        0,
        cv2.IMWRITE_JPEG_PROGRESSIVE,
        0,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420,
    ]
    ok, encoded = cv2.imencode(".jpg", image, params)
    if not ok:
        raise RuntimeError(f"JPEG encoding of a {image.shape} image failed")
    return encoded.tobytes()


def ground_homography(
    cam2world: np.ndarray, intrinsics: np.ndarray, plane: GroundPlane
) -> np.ndarray:
    """The 3 x 3 map pixel (u, v, 1) -> homogeneous world (x, y, 1) of where the pixel's ray
    meets `plane` (for rays that meet it in front of the camera)."""
    rotation, centre = cam2world[:3, :3], cam2world[:3, 3]
    n = np.asarray(plane.normal, float)
    k = plane.offset - n @ centre
    # The hit is centre + k / (n . d) * d for the ray d: linear in d once scaled by n . d.
    hit = np.stack([centre[0] * n + k * np.eye(3)[0], centre[1] * n + k * np.eye(3)[1], n])
    return hit @ rotation @ np.linalg.inv(intrinsics)


def _white_balance(temperature: float) -> np.ndarray:
    """BGR gains of a colour temperature shift in [-1, 1] (cool ... warm)."""
    return np.array([1.0 - 0.05 * temperature, 1.0, 1.0 + 0.05 * temperature], np.float32)


class CameraRenderer:
    """Renders the images of cameras looking at one painted world on one ground plane."""

    def __init__(self, painter: GroundPainter, plane: GroundPlane, seed: int) -> None:
        self._painter = painter
        self._plane = plane
        self._normal = np.asarray(plane.normal, float)
        self._offset = float(plane.offset)
        self._seed = seed
        self._noise: dict[tuple[int, int, float], np.ndarray] = {}

    def _noise_bank(self, height: int, width: int, sigma: float) -> np.ndarray:
        """Sensor noise a little larger than the image, drawn once per image size."""
        key = (height, width, sigma)
        if key not in self._noise:
            rng = np.random.default_rng([self._seed, 1, height, width])
            shape = (height + _NOISE_MARGIN, width + _NOISE_MARGIN, 3)
            self._noise[key] = sigma * rng.standard_normal(shape, np.float32)
        return self._noise[key]

    def render(
        self,
        intrinsics: np.ndarray,
        cam2world: np.ndarray,
        width: int,
        height: int,
        settings: ImageSettings,
        frame_rng: np.random.Generator,
    ) -> np.ndarray:
        """The BGR image [height, width, 3] of a camera at `cam2world` (x right, y down, z
        forward) with pinhole `intrinsics`; `frame_rng` draws this frame's exposure and noise."""
        intrinsics = np.asarray(intrinsics, float)
        cam2world = np.asarray(cam2world, float)
        patch = self._painter.patch_around(cam2world[:2, 3])
        to_world = ground_homography(cam2world, intrinsics, self._plane)
        ground = cv2.warpPerspective(
            patch.image,
            patch.world_to_pixel @ to_world,
            (width, height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # The smooth terms (haze, sky, vignette, exposure) on a coarse grid, resized: at the
        # horizon the ground is fully hazed to the sky's colour, so they are continuous there.
        gain = frame_rng.uniform(0.78, 1.22) * _white_balance(frame_rng.uniform(-1.0, 1.0))
        weight, light = self._atmosphere(intrinsics, cam2world, width, height, frame_rng)
        size = (width, height)
        weight = cv2.resize(weight * gain, size, interpolation=cv2.INTER_LINEAR)
        light = cv2.resize(light * gain, size, interpolation=cv2.INTER_LINEAR)
        dy, dx = frame_rng.integers(0, _NOISE_MARGIN, 2)
        noise = self._noise_bank(height, width, settings.noise_sigma)
        light += noise[dy : dy + height, dx : dx + width]
        surface = cv2.multiply(ground, weight, dtype=cv2.CV_32F)
        return cv2.add(surface, light, dtype=cv2.CV_8U)

    def _atmosphere(
        self,
        intrinsics: np.ndarray,
        cam2world: np.ndarray,
        width: int,
        height: int,
        frame_rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """On a grid `_COARSE` times coarser: the weight of the painted ground (1 - haze, times
        the vignette) [h, w, 1] and the light of haze and sky (times the vignette) [h, w, 3]."""
        coarse_w, coarse_h = max(2, -(-width // _COARSE)), max(2, -(-height // _COARSE))
        # Full-image coordinates of the coarse pixel centres (cv2.resize's convention).
        u = ((np.arange(coarse_w) + 0.5) * width / coarse_w - 0.5)[None, :]
        v = ((np.arange(coarse_h) + 0.5) * height / coarse_h - 0.5)[:, None]
        ray = cam2world[:3, :3] @ np.linalg.inv(intrinsics)  # pixel -> world direction
        rows = [r[0] * u + r[1] * v + r[2] for r in ray]
        length = np.sqrt(rows[0] ** 2 + rows[1] ** 2 + rows[2] ** 2)
        rise = sum(n * row for n, row in zip(self._normal, rows, strict=True)) / length
        is_ground = rise < -1e-4
        height_above = float(self._normal @ cam2world[:3, 3] - self._offset)
        distance = np.where(is_ground, height_above / np.maximum(-rise, 1e-9), np.inf)
        haze = 1.0 - np.exp(-distance / _HAZE_DISTANCE)
        edge = np.clip((distance - 0.75 * VIEW_RADIUS) / (0.25 * VIEW_RADIUS), 0.0, 1.0)
        haze = np.maximum(haze, edge * edge * (3 - 2 * edge))

        zenith = _SKY_ZENITH + frame_rng.uniform(-1.0, 1.0) * _SKY_ZENITH_SPREAD
        up = np.sqrt(np.clip(rise, 0.0, 1.0))[..., None]
        sky = _SKY_HORIZON + (zenith - _SKY_HORIZON) * up
        light = np.where(is_ground[..., None], haze[..., None] * _SKY_HORIZON, sky)
        vignette = 1.0 - 0.35 * (((u + 0.5) / width - 0.5) ** 2 + ((v + 0.5) / height - 0.5) ** 2)
        weight = ((1.0 - haze) * vignette)[..., None]
        return weight.astype(np.float32), (light * vignette[..., None]).astype(np.float32)
