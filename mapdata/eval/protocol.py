"""Evaluation protocols as data: one small versioned JSON config per protocol.

A protocol (mapdata/eval/protocols/<name>.json, as nuscenes-devkit ships its detection
configs) says how many points each line is resampled to and which named mean APs are taken
over which thresholds, possibly depending on the ROI (StreamMapNet's thresholds do). Applied
to a GT cache's ROI it gives a `Scoring`, what `evaluate` runs with. Everything else (the
Chamfer distance, the per-frame greedy matching, the pooled VOC-area AP) is the same code for
every protocol, because the protocols shipped here agree on it.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

PROTOCOLS = ("maptr", "streammapnet")
_ROI_TOLERANCE_M = 1e-6


class ProtocolError(ValueError):
    """A protocol that does not apply (no thresholds for the ROI at hand)."""


@dataclass(frozen=True)
class Scoring:
    """What one evaluation applies: the protocol's name and version, points per resampled
    line, and the named mean APs with their thresholds (metres), in the protocol's order."""

    protocol: str
    version: int
    num_points: int
    mean_aps: dict[str, tuple[float, ...]]

    @property
    def ap_thresholds(self) -> tuple[float, ...]:
        """Every threshold of the mean APs, ascending: the default AP columns."""
        return tuple(sorted({t for thresholds in self.mean_aps.values() for t in thresholds}))

    def to_json_dict(self) -> dict[str, Any]:
        """The `"protocol"` record of the result JSON."""
        return {
            "name": self.protocol,
            "version": self.version,
            "num_points": self.num_points,
            "mean_aps": {name: list(t) for name, t in self.mean_aps.items()},
        }


@dataclass(frozen=True)
class _ThresholdSet:
    roi_size_m: tuple[float, float] | None  # (x extent, y extent); None: any ROI
    mean_aps: dict[str, tuple[float, ...]]


@dataclass(frozen=True)
class Protocol:
    """One protocol config: name, version, provenance, resampling and threshold sets."""

    name: str
    version: int
    source: dict[str, str]
    num_points: int
    threshold_sets: tuple[_ThresholdSet, ...]

    def scoring(self, roi: tuple[float, float, float, float]) -> Scoring:
        """The scoring for a GT cache of this ROI (x_min, y_min, x_max, y_max, metres);
        ProtocolError when the protocol defines no thresholds for its size."""
        size = (roi[2] - roi[0], roi[3] - roi[1])
        for entry in self.threshold_sets:
            wanted = entry.roi_size_m
            if wanted is None or all(
                math.isclose(a, b, abs_tol=_ROI_TOLERANCE_M)
                for a, b in zip(size, wanted, strict=True)
            ):
                return Scoring(self.name, self.version, self.num_points, dict(entry.mean_aps))
        known = " and ".join(
            f"{w:g} x {h:g} m"
            for w, h in (e.roi_size_m for e in self.threshold_sets if e.roi_size_m)
        )
        raise ProtocolError(
            f"protocol {self.name} defines thresholds for ROIs of {known} (x by y); this "
            f"cache's ROI is {size[0]:g} x {size[1]:g} m"
        )


@functools.cache
def load_protocol(name: str) -> Protocol:
    """The shipped config of protocol `name` (one of PROTOCOLS)."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}")
    text = resources.files("mapdata.eval").joinpath("protocols", f"{name}.json").read_text()
    data = json.loads(text)
    sets = tuple(
        _ThresholdSet(
            None if entry["roi_size_m"] is None else _pair(entry["roi_size_m"]),
            {key: tuple(float(t) for t in values) for key, values in entry["mean_aps"].items()},
        )
        for entry in data["threshold_sets"]
    )
    return Protocol(
        data["name"], int(data["version"]), data["source"], int(data["num_points"]), sets
    )


def _pair(values: list[float]) -> tuple[float, float]:
    width, height = (float(v) for v in values)
    return width, height


# The default protocol: docs/gt_rules.md's (MapTR's) scoring, the same for every ROI.
MAPTR_SCORING = load_protocol("maptr").scoring((-30.0, -15.0, 30.0, 15.0))
