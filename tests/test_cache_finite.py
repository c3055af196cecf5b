"""A NaN or inf coordinate in a cache with valid checksums (written by other code, or edited)
is refused where it is read, naming the shard file, the sample and the column; commands exit 2
(`mapdata inspect --verify` reports it, exit 1); the writer refuses such samples."""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mapdata.cache import shards as shards_module
from mapdata.cache import writer as writer_module
from mapdata.cache.batch import SampleBatch
from mapdata.cache.finite import first_non_finite, first_non_finite_in_batch
from mapdata.cache.reader import MapCache
from mapdata.cache.verify import verify_cache
from mapdata.cache.writer import CacheWriter
from mapdata.cli import evaluate_map, train_mapgr
from mapdata.cli import main as mapdata_main
from mapdata.errors import InputError
from mapdata.eval import load_gt, write_predictions
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.synthetic.road_scenes import DATASET, road_samples
from mapdata.types import GTConfig, MapSample
from tests.conftest import MAPGR_GT_CONFIG

COLUMNS = ("instance_polyline", "instance_points")
BAD_INDEX, BAD_INSTANCE = 8, 1  # the sample (in the second shard) and its instance


def poisoned(sample: MapSample, column: str, instance: int, value: float) -> MapSample:
    """The sample with one coordinate of `instance` in `column` replaced by `value`."""
    if column == "instance_points":
        points = sample.instance_points.copy()
        points[instance, 3, 1] = value
        return replace(sample, instance_points=points)
    lines = [line.copy() for line in sample.instance_polyline]
    lines[instance][1, 0] = value
    return replace(sample, instance_polyline=lines)


def write_unchecked(
    out: Path,
    samples: list[MapSample],
    config: GTConfig,
    monkeypatch: pytest.MonkeyPatch,
    dataset: str = "synthetic",
    split: str = "val",
    **options: int,
) -> Path:
    """A cache written without the writer's sample check, as another tool might write one
    (its manifest and checksums are valid)."""
    with monkeypatch.context() as patch:
        for module in (writer_module, shards_module):
            patch.setattr(module, "check_sample", lambda *args: None)
        with CacheWriter(out, config, dataset, split, **options) as writer:
            for sample in samples:
                writer.add(sample)
    return out


@pytest.fixture(params=[(c, v) for c in COLUMNS for v in (math.nan, math.inf)], ids=str)
def bad_cache(
    request: pytest.FixtureRequest, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> tuple[Path, str, str]:
    """12 samples in 2 shards of row groups of 2; sample 8 has one bad coordinate."""
    column, value = request.param
    config = GTConfig()
    samples = synthetic_samples(12, config, counts=(3, 1, 2))
    samples[BAD_INDEX] = poisoned(samples[BAD_INDEX], column, BAD_INSTANCE, value)
    out = write_unchecked(
        tmp_path / "c", samples, config, monkeypatch, shard_size=6, row_group_size=2
    )
    return out, samples[BAD_INDEX].sample_id, column


def expected_error(cache: Path, sample_id: str, column: str) -> str:
    shard = next(
        path
        for path in sorted(cache.glob("part-*.parquet"))
        if sample_id in pq.read_table(path, columns=["sample_id"])["sample_id"].to_pylist()
    )
    return re.escape(
        f"{shard} [{sample_id}]: column {column!r}, instance {BAD_INSTANCE}: non-finite coordinate"
    )


def test_every_read_path_names_the_shard_sample_and_column(
    bad_cache: tuple[Path, str, str],
) -> None:
    cache_dir, sample_id, column = bad_cache
    message = expected_error(cache_dir, sample_id, column)
    cache = MapCache(cache_dir)
    position = cache.index_of(sample_id)
    with pytest.raises(InputError, match=message):
        cache[position]
    with pytest.raises(InputError, match=message):
        cache.read_batch([0, position])
    with pytest.raises(InputError, match=message):
        list(cache)
    with pytest.raises(InputError, match=message):
        cache.read_columns([column])
    if column == "instance_polyline":  # the evaluator's GT reads polylines only
        with pytest.raises(InputError, match=message):
            load_gt(cache_dir)
    # Rows of other row groups still read.
    assert cache[0].sample_id == cache.sample_ids[0]
    assert len(cache.read_batch([0, 1, len(cache) - 1])) == 3
    (problem,) = verify_cache(cache_dir).problems
    assert re.match(message, problem)


def test_evaluate_show_and_inspect_exit_with_the_message(
    bad_cache: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache_dir, sample_id, column = bad_cache
    message = expected_error(cache_dir, sample_id, column)
    ids = MapCache(cache_dir, columns=["sample_id"]).sample_ids
    predictions = tmp_path / "pred.parquet"
    empty = (np.zeros(0, np.int64), np.zeros(0, np.float32), [])
    write_predictions(predictions, dict.fromkeys(ids, empty))
    if column == "instance_polyline":  # evaluate_map reads the GT polylines
        assert evaluate_map.main(["--gt", str(cache_dir), "--pred", str(predictions)]) == 2
        assert re.search(message, capsys.readouterr().err)
    png = str(tmp_path / "show.png")
    assert mapdata_main.main(["show", str(cache_dir), "--sample", sample_id, "--out", png]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and "Traceback" not in err
    assert mapdata_main.main(["inspect", "--verify", str(cache_dir)]) == 1
    assert re.search(message, capsys.readouterr().err)


@pytest.mark.parametrize("column", COLUMNS)
def test_writer_refuses_non_finite_coordinates(tmp_path: Path, column: str) -> None:
    config = GTConfig()
    (sample,) = synthetic_samples(1, config, counts=(3, 1, 2))
    bad = poisoned(sample, column, BAD_INSTANCE, math.nan)
    with CacheWriter(tmp_path / "c", config, "synthetic", "val") as writer:
        pattern = rf"\[{re.escape(sample.sample_id)}\]: {column}\[{BAD_INSTANCE}\] has a non-finite"
        with pytest.raises(InputError, match=pattern):
            writer.add(bad)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("cache", "column", "index"),
    [
        ("train", "instance_points", 2),
        ("val", "instance_polyline", 3),
        ("val", "instance_points", 3),
    ],
)
def test_train_mapgr_exits_2_naming_the_sample(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    cache: str,
    column: str,
    index: int,
) -> None:
    """Training cache: found when a step reads the batch that holds it. Validation cache:
    its GT polylines before step 1, its points (second row group) at the first validation."""
    config = GTConfig(**MAPGR_GT_CONFIG)
    clean = road_samples(4, seed=0, config=config)
    bad = list(clean)
    bad[index] = poisoned(clean[index], column, BAD_INSTANCE, math.nan)
    caches = {
        name: write_unchecked(
            tmp_path / name, samples, config, monkeypatch, DATASET, "train", row_group_size=2
        )
        for name, samples in (("clean", clean), ("bad", bad))
    }
    data, val = (
        (caches["bad"], caches["clean"]) if cache == "train" else (caches["clean"], caches["bad"])
    )
    out = tmp_path / "run"
    args = ["--data", str(data), "--val-data", str(val), "--out", str(out), "--steps", "2"]
    args += ["--embed-dims", "32", "--num-queries", "8", "--num-layers", "3", "--grl-hidden", "64"]
    args += ["--batch-size", "2", "--threads", "1", "--quiet"]
    assert train_mapgr.main(args) == 2
    err = capsys.readouterr().err
    assert re.search(expected_error(caches["bad"], bad[index].sample_id, column), err), err
    assert "Traceback" not in err
    # Before step 1 unless only the validation's points are bad (then step 2 is checkpointed).
    assert (out / "checkpoint.pt").exists() == (cache == "val" and column == "instance_points")


@st.composite
def geometry(draw: st.DrawFn) -> tuple[pa.Table, SampleBatch, tuple[str, int, int] | None]:
    """Both geometry columns of a few rows (instances of 1-4 vertices, 2 points each), as a
    table in random chunks and as a decoded batch, with at most one bad coordinate; and
    where that coordinate is (column, row, instance of the row)."""
    counts = draw(st.lists(st.lists(st.integers(1, 4), max_size=3), min_size=1, max_size=6))
    rows_lines = [[np.zeros((k, 3), np.float32) for k in row] for row in counts]
    rows_points = [np.zeros((len(row), 2, 3), np.float32) for row in counts]
    where: tuple[str, int, int] | None = None
    spots = [(r, i) for r, row in enumerate(counts) for i in range(len(row))]
    if spots and draw(st.booleans()):
        row, instance = draw(st.sampled_from(spots))
        value = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        column = draw(st.sampled_from(COLUMNS))
        if column == "instance_points":
            rows_points[row][instance, draw(st.integers(0, 1)), draw(st.integers(0, 2))] = value
        else:
            line = rows_lines[row][instance]
            line[draw(st.integers(0, len(line) - 1)), draw(st.integers(0, 2))] = value
        where = (column, row, instance)
    table = pa.table(
        {
            "instance_polyline": pa.array(
                [[line.tolist() for line in row] for row in rows_lines],
                pa.list_(pa.list_(pa.list_(pa.float32(), 3))),
            ),
            "instance_points": pa.array(
                [points.reshape(-1, 6).tolist() for points in rows_points],
                pa.list_(pa.list_(pa.float32(), 6)),
            ),
        }
    )
    cuts = sorted(draw(st.lists(st.integers(0, len(counts)), max_size=3)))
    bounds = [0, *cuts, len(counts)]
    chunks = [table.slice(a, b - a) for a, b in itertools.pairwise(bounds)]
    lines = [line for row in rows_lines for line in row]
    batch = SampleBatch(
        sample_ids=[f"s{r}" for r in range(len(counts))],
        instance_start=np.r_[0, np.cumsum([len(row) for row in counts])].astype(np.int64),
        instance_class=np.zeros(len(lines), np.int8),
        instance_closed=np.zeros(len(lines), np.bool_),
        vertex_start=np.r_[0, np.cumsum([len(line) for line in lines])].astype(np.int64),
        vertices=np.concatenate([*lines, np.zeros((0, 3), np.float32)]),
        points=np.concatenate([*rows_points, np.zeros((0, 2, 3), np.float32)]),
        masks=None,
    )
    return pa.concat_tables(chunks), batch, where


@given(geometry())
def test_non_finite_is_located_in_tables_and_batches(
    case: tuple[pa.Table, SampleBatch, tuple[str, int, int] | None],
) -> None:
    table, batch, where = case
    for found in (first_non_finite(table), first_non_finite_in_batch(batch)):
        if where is None:
            assert found is None
        else:
            assert found is not None
            assert (found.column, found.row, found.instance) == where
            assert not math.isfinite(found.value)
