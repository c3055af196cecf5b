"""The dataset converter interface: the registry, picklable converters, options, listings."""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path

import pytest

from mapdata.converters.av2 import Av2Converter
from mapdata.converters.base import DatasetConverter
from mapdata.converters.nuscenes import NuScenesConverter
from mapdata.converters.registry import CONVERTERS, get_converter
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_split
from mapdata.types import GTConfig


def test_the_registry_finds_every_dataset_folder() -> None:
    assert {"av2": Av2Converter, "nuscenes": NuScenesConverter} == CONVERTERS
    assert get_converter("nuscenes") is NuScenesConverter
    with pytest.raises(ValueError, match=r"unknown dataset 'kitti'; known: \['av2', 'nuscenes'\]"):
        get_converter("kitti")
    for cls in CONVERTERS.values():
        assert issubclass(cls, DatasetConverter)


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
