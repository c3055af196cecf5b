"""The dataset converter interface: the registry, picklable converters, options, listings."""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path

import numpy as np
import pytest

from mapdata.converters.av2 import Av2Converter
from mapdata.converters.base import DatasetConverter
from mapdata.converters.nuscenes import NuScenesConverter
from mapdata.converters.profile import DatasetProfile
from mapdata.converters.registry import dataset_names, get_converter, get_profile
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.types import GTConfig


def test_the_registry_finds_every_dataset_folder() -> None:
    assert dataset_names() == ("av2", "nuscenes")
    assert get_converter("nuscenes") is NuScenesConverter
    assert get_converter("av2") is Av2Converter
    with pytest.raises(ValueError, match=r"unknown dataset 'kitti'; known: \['av2', 'nuscenes'\]"):
        get_converter("kitti")
    with pytest.raises(ValueError, match=r"unknown dataset 'kitti'"):
        get_profile("kitti")
    for name in dataset_names():
        cls = get_converter(name)
        profile = get_profile(name)
        assert issubclass(cls, DatasetConverter) and cls.name == name
        assert isinstance(profile, DatasetProfile) and profile.name == name


def test_the_profiles_hold_the_baselines_facts() -> None:
    nuscenes, av2 = get_profile("nuscenes"), get_profile("av2")
    assert nuscenes.cameras == (
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_FRONT_LEFT",
        "CAM_BACK",
        "CAM_BACK_LEFT",
        "CAM_BACK_RIGHT",
    )
    assert av2.cameras == (
        "ring_front_center",
        "ring_front_right",
        "ring_front_left",
        "ring_rear_right",
        "ring_rear_left",
        "ring_side_right",
        "ring_side_left",
    )
    assert (nuscenes.baseline_origin, av2.baseline_origin) == ("lidar", "ego")
    assert (nuscenes.eval_interval, av2.eval_interval) == (1, 4)
    assert (nuscenes.maptr_dims, av2.maptr_dims) == (2, 3)
    assert NuScenesConverter.default_origin == nuscenes.baseline_origin
    assert Av2Converter.default_origin == av2.baseline_origin


def test_profile_axes_and_tokens_round_trip() -> None:
    points = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]])
    nuscenes, av2 = get_profile("nuscenes"), get_profile("av2")
    assert nuscenes.to_maptr_axes(points).tolist() == [[-2.0, 1.0], [-0.5, -4.0]]
    assert av2.to_maptr_axes(points).tolist() == [[1.0, 2.0], [-4.0, 0.5]]
    for profile in (nuscenes, av2):
        back = profile.from_maptr_axes(profile.to_maptr_axes(points))
        assert back.tolist() == points[:, :2].tolist()
    assert av2.maptr_token("log-a_b/315") == "log-a_b_315"
    assert av2.sample_id_of_token("log-a_b_315") == "log-a_b/315"
    assert nuscenes.maptr_token("abc") == nuscenes.sample_id_of_token("abc") == "abc"
    with pytest.raises(ValueError, match="is not"):
        av2.sample_id_of_token("log_x")
    assert av2.protocol_line(4) == (
        "scoring every 4th frame (av2 protocol: every 4th frame of the split sorted by time)"
    )
    assert nuscenes.protocol_line(2).startswith("scoring every 2nd frame (--interval 2;")


def test_a_converter_is_picklable_and_a_task_converter(tmp_path: Path) -> None:
    specs = [SyntheticAv2Log(f"log-{seed}", seed=seed, num_sweeps=2) for seed in (1, 2)]
    write_av2_split(tmp_path / "av2", "val", specs)
    converter = Av2Converter(tmp_path / "av2", "val", GTConfig(), frames="poses", hz=5.0)
    assert callable(converter.convert_task) and callable(converter.worker_init)
    listing = converter.list_tasks()
    assert [t.scene_id for t in listing.tasks] == ["log-1", "log-2"] and listing.notes == ()
    clone = pickle.loads(pickle.dumps(converter))
    task = pickle.loads(pickle.dumps(listing.tasks[0]))
    ours = converter.convert_task(listing.tasks[0], frozenset())
    theirs = clone.convert_task(task, frozenset())
    assert [s.sample_id for s in ours] == [s.sample_id for s in theirs] and ours
    assert converter.source_options() == {
        "frames": "poses",
        "hz": 5.0,
        "include_failed_logs": False,
    }
    assert set(converter.versions()) == {"av2"}


def test_from_args_reads_the_options_add_arguments_defines() -> None:
    for cls, argv in (
        (Av2Converter, ["--root", "r", "--split", "val", "--frames", "poses", "--hz", "2"]),
        (NuScenesConverter, ["--root", "r", "--version", "v1.0-mini", "--split", "mini_val"]),
    ):
        parser = argparse.ArgumentParser()
        cls.add_arguments(parser)
        converter = cls.from_args(parser.parse_args(argv), GTConfig(origin=cls.default_origin))
        assert converter.name == cls.name
    nuscenes = NuScenesConverter("r", "v1.0-mini", "mini_val", GTConfig(origin="lidar"))
    assert nuscenes.source_options() == {"version": "v1.0-mini"}


@pytest.mark.parametrize("hz", [0.0, -1.0, float("inf"), float("nan")])
def test_av2_refuses_a_frame_rate_that_is_not_finite_and_positive(hz: float) -> None:
    with pytest.raises(ValueError, match="--hz must be a finite number > 0"):
        Av2Converter(Path("r"), "val", GTConfig(), frames="poses", hz=hz)
