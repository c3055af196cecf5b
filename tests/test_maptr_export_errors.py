"""export_maptr on caches that cannot give the baseline's pickle: exit 2 naming what is missing."""

from __future__ import annotations

import errno
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from maptr_caches import write_av2_cache

from mapdata.cache import MapCache
from mapdata.cache.format2 import FORMAT_2_COLUMNS
from mapdata.cli.export_maptr import main as export_main
from mapdata.cli.prepare_av2 import main as prepare_av2
from mapdata.cli.prepare_nuscenes import main as prepare_nuscenes
from mapdata.compat.maptr_export import maptr_annotations
from mapdata.compat.maptr_export_av2 import AV2_CAMERAS
from mapdata.compat.maptr_export_table import read_export_table
from mapdata.synthetic.av2 import SyntheticAv2Log, write_av2_log
from mapdata.synthetic.nuscenes import write_nuscenes


def _export(cache: Path, tmp_path: Path) -> int:
    out = tmp_path / "out.pkl"
    code = export_main(["--cache", str(cache), "--root", "data", "--out", str(out)])
    assert (code == 0) == out.exists()  # nothing half-written on failure
    return code


def test_poses_only_cache_exits_2_naming_the_cameras(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    split = tmp_path / "av2" / "val"
    write_av2_log(split, SyntheticAv2Log("log-p", seed=3, num_sweeps=4, with_sensors=False))
    cache = tmp_path / "cache"
    argv = ["--root", str(tmp_path / "av2"), "--split", "val", "--out", str(cache)]
    assert prepare_av2([*argv, "--frames", "poses", "--workers", "1"]) == 0
    assert _export(cache, tmp_path) == 2
    error = capsys.readouterr().err
    assert "has no cameras" in error and "ring_front_center" in error and str(cache) in error


def test_cache_of_format_1_exits_2_naming_the_missing_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = write_av2_cache(tmp_path)
    for shard in sorted(cache.glob("part-*.parquet")):
        table = pq.read_table(shard).drop_columns(list(FORMAT_2_COLUMNS))
        pq.write_table(table, shard)
    assert MapCache(cache)[0].lidar_path is None  # still readable
    assert _export(cache, tmp_path) == 2
    error = capsys.readouterr().err
    assert "the lidar file of each sample (cache format 2)" in error
    assert "--overwrite" in error


def test_nuscenes_cache_in_the_ego_frame_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "nus"
    write_nuscenes(root, num_scenes=2, samples_per_scene=3, seed=4, mask_resolution=None)
    cache = tmp_path / "cache"
    argv = ["--root", str(root), "--version", "v1.0-mini", "--split", "mini_train"]
    assert prepare_nuscenes([*argv, "--out", str(cache), "--origin", "ego", "--workers", "1"]) == 0
    assert _export(cache, tmp_path) == 2
    assert "--origin lidar" in capsys.readouterr().err


def test_a_failed_write_exits_1_leaving_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = write_av2_cache(tmp_path)

    def full_disk(obj: object, file: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("mapdata.compat.maptr_export.dump_portable", full_disk)
    out = tmp_path / "out.pkl"
    argv = ["--cache", str(cache), "--root", str(tmp_path / "av2"), "--out", str(out)]
    assert export_main(argv) == 1
    assert not out.exists() and not list(tmp_path.glob(".out.pkl.tmp-*"))


def test_centerline_instances_go_under_their_class_name(tmp_path: Path) -> None:
    table = read_export_table(MapCache(write_av2_cache(tmp_path)), AV2_CAMERAS, nuscenes=False)
    classes = table.instance_class.copy()
    classes[::3] = 3  # as a cache with the centerline class (id 3) holds them
    table = replace(table, instance_class=classes)
    names = ("divider", "ped_crossing", "boundary", "centerline")
    annotations = maptr_annotations(table, names, "av2")
    assert all(list(a) == list(names) for a in annotations)
    starts = table.instance_start
    for b, annotation in enumerate(annotations):
        rows = np.arange(starts[b], starts[b + 1])
        centre = rows[classes[rows] == 3]
        assert len(annotation["centerline"]) == len(centre) > 0
        for line, row in zip(annotation["centerline"], centre, strict=True):
            a, z = table.vertex_start[row], table.vertex_start[row + 1]
            assert np.array_equal(line, table.vertices[a:z].astype(np.float64))
    with pytest.raises(ValueError, match="class id 3"):
        maptr_annotations(table, names[:3], "av2")
