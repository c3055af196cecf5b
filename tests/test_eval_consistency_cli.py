"""The predictions file's track_id column and `evaluate_map --consistency`."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mapdata.cache.schema import COLUMN_NAMES
from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main
from mapdata.errors import InputError
from mapdata.eval.gt import TRACK_COLUMN
from mapdata.eval.predictions import read_predictions, read_track_ids, write_predictions
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample

CONFIG = GTConfig()


def write_cache(out: Path, samples: list[MapSample]) -> Path:
    with CacheWriter(out, CONFIG, "synthetic", "val") as writer:
        for sample in samples:
            writer.add(sample)
    return out


def samples(with_ids: bool) -> list[MapSample]:
    made = synthetic_samples(6, CONFIG, samples_per_scene=3, counts=(2, 1, 2), with_mask=False)
    if not with_ids:
        return made
    return [replace(s, instance_track_id=np.arange(s.num_instances, dtype=np.int64)) for s in made]


def perfect_predictions(made: list[MapSample]) -> dict:
    return {
        s.sample_id: (
            s.instance_class.astype(np.int64),
            np.linspace(0.9, 0.5, s.num_instances),
            [line[:, :2] for line in s.instance_polyline],
        )
        for s in made
    }


def test_track_id_column_round_trip(tmp_path: Path) -> None:
    made = samples(False)
    predictions = perfect_predictions(made)
    ids = {sid: np.arange(len(c), dtype=np.int64) + 5 for sid, (c, _, _) in predictions.items()}
    path = tmp_path / "pred.parquet"
    write_predictions(path, predictions, track_ids=ids)
    read = read_track_ids(path)
    assert read is not None and read.keys() == ids.keys()
    assert all(np.array_equal(read[sid], ids[sid]) for sid in ids)
    assert read_predictions(path).keys() == predictions.keys()  # the plain reader ignores it
    write_predictions(tmp_path / "plain.parquet", predictions)
    assert read_track_ids(tmp_path / "plain.parquet") is None
    first = next(iter(ids))
    with pytest.raises(ValueError, match="track ids for"):
        write_predictions(
            tmp_path / "bad.parquet", predictions, track_ids={**ids, first: ids[first][:1]}
        )


def test_a_track_id_count_that_differs_is_named(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "pred.parquet"
    write_predictions(path, perfect_predictions(samples(False)))
    table = pq.read_table(path)
    rows = [[1] for _ in range(table.num_rows)]
    pq.write_table(table.append_column("track_id", pa.array(rows, pa.list_(pa.int64()))), path)
    with pytest.raises(InputError, match="track ids for 5 predictions"):
        read_track_ids(path)


def test_consistency_refuses_a_cache_without_ids(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    made = samples(False)
    cache = write_cache(tmp_path / "cache", made)
    predictions = perfect_predictions(made)
    plain, tracked = tmp_path / "plain.parquet", tmp_path / "tracked.parquet"
    write_predictions(plain, predictions)
    ids = {sid: np.arange(len(c), dtype=np.int64) for sid, (c, _, _) in predictions.items()}
    write_predictions(tracked, predictions, track_ids=ids)
    assert main(["--gt", str(cache), "--pred", str(plain), "--consistency"]) == 2
    assert "track_id column" in capsys.readouterr().err
    if TRACK_COLUMN not in COLUMN_NAMES:  # this format cannot hold ids at all
        assert main(["--gt", str(cache), "--pred", str(tracked), "--consistency"]) == 2
        assert "rebuild the cache with a mapdata that writes track ids" in capsys.readouterr().err
    assert main(["--gt", str(cache), "--pred", str(tracked)]) == 0  # plain AP as before


@pytest.mark.skipif(
    TRACK_COLUMN not in COLUMN_NAMES, reason="this cache format has no instance_track_id column"
)
def test_consistency_adds_c_map_and_keeps_the_plain_ap(tmp_path: Path) -> None:
    made = samples(True)
    cache = write_cache(tmp_path / "cache", made)
    predictions = perfect_predictions(made)
    ids = {sid: np.arange(len(c), dtype=np.int64) for sid, (c, _, _) in predictions.items()}
    switched = {sid: (v + 100 * (i % 2)) for i, (sid, v) in enumerate(ids.items())}
    steady, flipping = tmp_path / "steady.parquet", tmp_path / "flipping.parquet"
    write_predictions(steady, predictions, track_ids=ids)
    write_predictions(flipping, predictions, track_ids=switched)
    documents = {}
    for name, path in (("plain", steady), ("steady", steady), ("flipping", flipping)):
        out = tmp_path / f"{name}.json"
        extra = [] if name == "plain" else ["--consistency"]
        assert main(["--gt", str(cache), "--pred", str(path), "--json", str(out), *extra]) == 0
        documents[name] = json.loads(out.read_text())
    assert "C-mAP" not in documents["plain"]
    for name in ("steady", "flipping"):
        assert documents[name]["ap"] == documents["plain"]["ap"]
    assert documents["steady"]["C-mAP"] == documents["steady"]["consistency"]["mAP"]
    assert documents["flipping"]["C-mAP"] < documents["flipping"]["consistency"]["mAP"]
