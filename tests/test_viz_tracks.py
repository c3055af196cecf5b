"""`mapdata show --tracks`: consecutive frames of a scene, each id in one colour in every panel;
a cache without ids exits 2."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.cli.show import main as show_main
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample
from mapdata.viz.layout import make_layout
from mapdata.viz.tracks import TRACK_COLOURS, render_tracks, scene_window, track_colours

CONFIG = GTConfig(roi=(-20.0, -10.0, 20.0, 10.0), num_points=5, resolution=0.5)


def _write(out: Path, samples: list[MapSample]) -> Path:
    with CacheWriter(out, CONFIG, "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    return out


def _tracked(count: int = 8) -> list[MapSample]:
    return [
        replace(s, instance_track_id=np.arange(s.num_instances, dtype=np.int64) + 3)
        for s in synthetic_samples(count, CONFIG, samples_per_scene=4)
    ]


def test_the_window_is_the_next_frames_of_the_scene_in_time_order(tmp_path: Path) -> None:
    samples = _tracked()
    cache = _write(tmp_path / "c", samples[::-1])
    first = next(i for i, s in enumerate(_cache_rows(cache)) if s == samples[2].sample_id)
    window, _ = scene_window(cache, first, 3)
    # Two frames are left in the scene of four after the third one.
    assert [s.sample_id for s in window] == [samples[2].sample_id, samples[3].sample_id]


def _cache_rows(cache: Path) -> list[str]:
    from mapdata.cache.reader import MapCache

    return MapCache(cache).sample_ids


def test_each_panel_draws_every_id_in_its_colour(tmp_path: Path) -> None:
    samples = _tracked()[:3]
    image = render_tracks(samples, CONFIG, 2)
    width = make_layout(CONFIG, 2, 0).width
    colour = track_colours(samples)
    assert len(set(colour.values())) == min(len(colour), len(TRACK_COLOURS))
    assert image.shape[1] == 3 * width
    for k, sample in enumerate(samples):
        panel = image[:, k * width : (k + 1) * width]
        colours = {tuple(c) for c in panel.reshape(-1, 3).tolist()}
        assert sample.instance_track_id is not None
        for track in sample.instance_track_id.tolist():
            assert colour[track] in colours


def test_show_tracks_writes_a_png_and_a_cache_without_ids_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = _write(tmp_path / "c", _tracked())
    out = tmp_path / "t.png"
    assert show_main([str(cache), "--index", "0", "--tracks", "--out", str(out)]) == 0
    assert cv2.imread(str(out)) is not None
    plain = _write(tmp_path / "p", synthetic_samples(4, CONFIG, samples_per_scene=4))
    assert show_main([str(plain), "--tracks", "2", "--out", str(tmp_path / "x.png")]) == 2
    assert "no instance_track_id" in capsys.readouterr().err
    assert show_main([str(cache), "--tracks", "0"]) == 2
