"""nuScenes: tables, map expansion, the per-map index of the GT rules, and the converter."""

from mapdata.converters.nuscenes.converter import NuScenesConverter, NuScenesTask

CONVERTER = NuScenesConverter

__all__ = ["CONVERTER", "NuScenesConverter", "NuScenesTask"]
