"""export_maptr's output depends only on the cache's content: not on its row or shard order."""

from __future__ import annotations

import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache import CacheWriter
from mapdata.compat.maptr_export import export_maptr
from mapdata.compat.maptr_export_av2 import AV2_CAMERAS
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample

CONFIG = GTConfig(num_points=5, resolution=1.0)


def _av2_samples() -> list[MapSample]:
    """Two scenes of three frames with every export field, the baseline's camera names."""
    samples = synthetic_samples(6, CONFIG, samples_per_scene=3, with_mask=False)
    out = []
    for sample in samples:
        cameras = [
            replace(camera, name=name, ego2global=sample.ego2global + 0.5 * j)
            for j, (camera, name) in enumerate(zip(sample.cameras, AV2_CAMERAS, strict=True))
        ]
        out.append(
            replace(
                sample,
                dataset="av2",
                cameras=cameras,
                lidar_path=f"val/{sample.scene_id}/sensors/lidar/{sample.timestamp_ns}.feather",
                prev_sample_id="",
                next_sample_id="",
            )
        )
    return out


def _write(out: Path, samples: list[MapSample]) -> Path:
    with CacheWriter(out, CONFIG, "av2", "val", shard_size=2, row_group_size=1) as writer:
        for sample in samples:
            writer.add(sample)
    return out


@pytest.fixture(autouse=True)
def _dataset_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A dataset root `root` (relative, in the working directory) holding the samples' files,
    as the export checks."""
    monkeypatch.chdir(tmp_path)
    for sample in _av2_samples():
        assert sample.lidar_path is not None
        for path in (sample.lidar_path, *(c.path for c in sample.cameras)):
            (tmp_path / "root" / path).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / "root" / path).touch()


def test_same_pickle_whatever_the_row_order(tmp_path: Path) -> None:
    samples = _av2_samples()
    in_order = _write(tmp_path / "a", samples)
    shuffled = _write(tmp_path / "b", [samples[i] for i in (4, 5, 3, 1, 0, 2)])
    export_maptr(in_order, "root", tmp_path / "a.pkl")
    summary = export_maptr(shuffled, "root", tmp_path / "b.pkl")
    assert summary.num_samples == 6
    assert (tmp_path / "a.pkl").read_bytes() == (tmp_path / "b.pkl").read_bytes()
    export_maptr(in_order, "root", tmp_path / "c.pkl")  # and twice the same bytes
    assert (tmp_path / "a.pkl").read_bytes() == (tmp_path / "c.pkl").read_bytes()


def test_rows_in_scene_then_time_order_with_running_sample_idx(tmp_path: Path) -> None:
    samples = _av2_samples()
    cache = _write(tmp_path / "c", [samples[i] for i in (5, 0, 4, 1, 3, 2)])
    export_maptr(cache, "root", tmp_path / "c.pkl")
    with open(tmp_path / "c.pkl", "rb") as f:
        records = pickle.load(f)["samples"]
    want = sorted(samples, key=lambda s: (s.scene_id, s.timestamp_ns))
    assert [r["token"] for r in records] == [s.sample_id.replace("/", "_") for s in want]
    assert [r["sample_idx"] for r in records] == list(range(6))
    for record, sample in zip(records, want, strict=True):
        assert np.array_equal(record["e2g_rotation"], sample.ego2global[:3, :3])
        cam = record["cams"]["ring_rear_right"]
        assert cam["img_fpath"] == f"root/{sample.cameras[3].path}"
        assert np.array_equal(cam["e2g_translation"], sample.ego2global[:3, 3] + 1.5)
        assert np.allclose(cam["extrinsics"] @ sample.cameras[3].cam2ego, np.eye(4))
