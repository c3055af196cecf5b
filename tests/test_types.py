"""GTConfig validation, canonical JSON and hashing."""

from __future__ import annotations

import json

import pytest

from mapdata.types import GTConfig, num_orderings


def test_default_raster_shape_and_orderings() -> None:
    config = GTConfig()
    assert config.raster_shape == (3, 200, 100)
    assert num_orderings(config.num_points, "maptr_v2") == 19
    assert num_orderings(config.num_points, "full") == 38
    assert num_orderings(2, "maptr_v2") == 2
    assert GTConfig(merged_mask=True).raster_shape == (1, 200, 100)
    with pytest.raises(ValueError, match="ordering"):
        num_orderings(20, "v4")


def test_ordering_is_not_part_of_the_config() -> None:
    """Orderings are derived at read time: the mode is no GTConfig field and no hash input."""
    assert "ordering" not in GTConfig().to_dict()
    with pytest.raises(TypeError):
        GTConfig(ordering="full")  # type: ignore[call-arg]


def test_json_round_trip_and_hash_is_stable() -> None:
    config = GTConfig(roi=(-50, -25, 50, 25), num_points=30, origin="lidar", resolution=0.5)
    again = GTConfig.from_dict(json.loads(config.to_json()))
    assert again == config
    assert again.config_hash == config.config_hash
    assert config.config_hash != GTConfig().config_hash
    assert json.loads(config.to_json())["roi"] == [-50.0, -25.0, 50.0, 25.0]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"roi": (10, -15, -10, 15)}, "roi"),
        ({"roi": (0, 0, 0, 1)}, "roi"),
        ({"roi": (0, 0, float("nan"), 1)}, "roi"),
        ({"num_points": 1}, "num_points"),
        ({"num_points": 2.5}, "num_points"),
        ({"origin": "lidar_top"}, "origin"),
        ({"gt_style": "maptr"}, "gt_style"),
        ({"resolution": 0}, "resolution"),
        ({"resolution": 0.7}, "resolution"),
        ({"thickness": 0}, "thickness"),
        ({"classes": ("divider",)}, "classes"),
    ],
)
def test_bad_values_raise_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GTConfig(**kwargs)


def test_unknown_field_in_dict_is_rejected() -> None:
    with pytest.raises(ValueError, match="bogus"):
        GTConfig.from_dict({"bogus": 1})
