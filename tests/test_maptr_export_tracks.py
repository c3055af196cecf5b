"""export_maptr --tracks: MapTracker's GT track file from the cache's ids, aligned with the
exported annotation, independent of row order; a cache without ids is refused up front."""

from __future__ import annotations

import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mapdata.cli.export_maptr import main as export_main
from mapdata.compat.maptr_export import export_maptr
from mapdata.compat.maptr_export_tracks import MAPTRACKER_LABELS
from mapdata.types import CLASS_NAMES, MapSample
from tests.test_maptr_export_order import _av2_samples, _write


@pytest.fixture(autouse=True)
def _dataset_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for sample in _av2_samples():
        assert sample.lidar_path is not None
        for path in (sample.lidar_path, *(c.path for c in sample.cameras)):
            (tmp_path / "root" / path).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / "root" / path).touch()


def _with_ids() -> list[MapSample]:
    """Ids that repeat across a scene's frames by instance position, in no sorted order."""
    return [
        replace(s, instance_track_id=(1000 - 7 * np.arange(s.num_instances)).astype(np.int64))
        for s in _av2_samples()
    ]


def test_the_track_file_follows_the_exported_annotation(tmp_path: Path) -> None:
    samples = _with_ids()
    cache = _write(tmp_path / "c", samples)
    export_maptr(cache, "root", tmp_path / "a.pkl", tracks=tmp_path / "t.pkl")
    records = pickle.loads((tmp_path / "a.pkl").read_bytes())["samples"]
    tracks = pickle.loads((tmp_path / "t.pkl").read_bytes())
    by_id = {s.sample_id.replace("/", "_"): s for s in samples}
    assert sorted(tracks) == sorted({s.scene_id for s in samples})
    seen: dict[tuple[str, int], tuple[int, int]] = {}
    for scene, entry in tracks.items():
        assert entry["sample_ids"] == [i for i, r in enumerate(records) if r["log_id"] == scene]
        assert len(entry["instance_ids"]) == len(entry["sample_ids"])
        for position, frame in zip(entry["sample_ids"], entry["instance_ids"], strict=True):
            record = records[position]
            sample = by_id[record["token"]]
            assert sorted(frame) == sorted(MAPTRACKER_LABELS[n] for n in CLASS_NAMES)
            for name in CLASS_NAMES:
                label = MAPTRACKER_LABELS[name]
                ours = sample.instance_track_id[sample.instance_class == CLASS_NAMES.index(name)]
                lines = record["annotation"][name]
                assert sorted(frame[label]) == list(range(len(lines)))
                for local, track in zip(range(len(lines)), ours.tolist(), strict=True):
                    # The same cache id is the same (label, global id) everywhere in a scene.
                    assert seen.setdefault((scene, track), (label, frame[label][local])) == (
                        label,
                        frame[label][local],
                    )
        for label in {label for (s, _), (label, _) in seen.items() if s == scene}:
            numbers = sorted(g for (s, _), (lab, g) in seen.items() if s == scene and lab == label)
            assert numbers == list(range(len(numbers)))  # dense per label from 0
    assert len(seen) == len({(s.scene_id, int(t)) for s in samples for t in s.instance_track_id})


def test_the_track_file_does_not_depend_on_row_order(tmp_path: Path) -> None:
    samples = _with_ids()
    a = _write(tmp_path / "a", samples)
    b = _write(tmp_path / "b", [samples[i] for i in (4, 5, 3, 1, 0, 2)])
    export_maptr(a, "root", tmp_path / "a.pkl", tracks=tmp_path / "ta.pkl")
    export_maptr(b, "root", tmp_path / "b.pkl", tracks=tmp_path / "tb.pkl")
    assert (tmp_path / "ta.pkl").read_bytes() == (tmp_path / "tb.pkl").read_bytes()


def test_a_cache_without_track_ids_exits_2_naming_a_sample_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = _write(tmp_path / "c", _av2_samples())
    argv = ["--cache", str(cache), "--root", "root", "--out", str(tmp_path / "a.pkl")]
    assert export_main([*argv, "--tracks", str(tmp_path / "t.pkl"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "no instance_track_id" in err and "--overwrite" in err
    assert not (tmp_path / "a.pkl").exists() and not (tmp_path / "t.pkl").exists()


def test_a_tracks_path_that_cannot_be_written_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache = _write(tmp_path / "c", _with_ids())
    argv = ["--cache", str(cache), "--root", "root", "--out", str(tmp_path / "a.pkl")]
    assert export_main([*argv, "--tracks", str(tmp_path / "no" / "t.pkl")]) == 2
    assert "--tracks" in capsys.readouterr().err
    assert export_main([*argv, "--tracks", str(tmp_path / "a.pkl")]) == 2
    assert "is the --out file" in capsys.readouterr().err
