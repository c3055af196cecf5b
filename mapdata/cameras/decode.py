"""Decoding one camera image at (close to) its target size, fast: libjpeg's reduced decoding
(`cv2.IMREAD_REDUCED_COLOR_2/4/8`) where the scale allows it, then at most one resize.

A missing, unreadable, truncated or wrongly sized file is an `InputError` naming the file and
the sample: never a black image.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mapdata.errors import InputError

# Reduction factor -> imread flag (EXIF orientation ignored: the intrinsics are the sensor's).
_REDUCED = {
    1: cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION,
    2: cv2.IMREAD_REDUCED_COLOR_2 | cv2.IMREAD_IGNORE_ORIENTATION,
    4: cv2.IMREAD_REDUCED_COLOR_4 | cv2.IMREAD_IGNORE_ORIENTATION,
    8: cv2.IMREAD_REDUCED_COLOR_8 | cv2.IMREAD_IGNORE_ORIENTATION,
}
# A JPEG ends with its EOI marker; a file cut short lacks it (libjpeg would fill the rest grey).
_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_JPEG_TAIL = 64  # bytes after EOI tolerated (padding some encoders write)


def reduction_factor(size: tuple[int, int], target: tuple[int, int]) -> int:
    """The largest of 1, 2, 4, 8 whose reduced decode is still at least `target` (w, h)."""
    factor = 1
    for candidate in (2, 4, 8):
        if all(-(-s // candidate) >= t for s, t in zip(size, target, strict=True)):
            factor = candidate
    return factor


def read_image(
    path: Path, size: tuple[int, int], target: tuple[int, int], sample_id: str
) -> np.ndarray:
    """BGR uint8 [h, w, 3] of the image at `path` recorded as `size` (w, h), resized to
    `target` (w, h) (INTER_AREA after a reduced decode)."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except FileNotFoundError:
        raise InputError(path, sample_id, "camera image missing") from None
    except OSError as error:
        raise InputError(path, sample_id, f"camera image unreadable: {error}") from error
    head, tail = data[:2].tobytes(), data[-_JPEG_TAIL:].tobytes()
    if head == _JPEG_START and _JPEG_END not in tail:
        raise InputError(path, sample_id, "camera image truncated (JPEG without its end marker)")
    factor = reduction_factor(size, target)
    image = cv2.imdecode(data, _REDUCED[factor])
    if image is None:
        raise InputError(path, sample_id, "camera image could not be decoded")
    height, width = image.shape[:2]
    if abs(width * factor - size[0]) >= factor or abs(height * factor - size[1]) >= factor:
        found = f"{width} x {height}" if factor == 1 else f"~{width * factor} x {height * factor}"
        raise InputError(
            path, sample_id, f"camera image is {found} px, the cache records {size[0]} x {size[1]}"
        )
    if (width, height) != tuple(target):
        image = cv2.resize(image, tuple(target), interpolation=cv2.INTER_AREA)
    return image
