"""Seeded photometric augmentation of camera images: brightness, contrast and saturation,
never geometric (the matrices stay exact). Lookup tables and one weighted sum per image."""

from __future__ import annotations

import zlib

import cv2
import numpy as np


def jitter_rng(seed: int, epoch: int, sample_id: str, camera: int) -> np.random.Generator:
    """The generator of one image's draw: the same (seed, epoch, sample, camera) give the same
    draw in any process (crc32 of the id, not Python's salted hash)."""
    return np.random.default_rng([seed, epoch, zlib.crc32(sample_id.encode()), camera])


def colour_jitter(image: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """A BGR uint8 image with brightness, contrast and saturation factors each drawn uniformly
    in [1 - strength, 1 + strength] (contrast about the image's mean grey)."""
    brightness, contrast, saturation = rng.uniform(1 - strength, 1 + strength, size=3)
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    mean = float(cv2.mean(grey)[0]) * brightness
    levels = np.arange(256, dtype=np.float64) * brightness
    table = np.clip((levels - mean) * contrast + mean, 0, 255).round().astype(np.uint8)
    out = cv2.LUT(image, table)
    grey3 = cv2.cvtColor(cv2.cvtColor(out, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    return cv2.addWeighted(out, saturation, grey3, 1.0 - saturation, 0.0)
