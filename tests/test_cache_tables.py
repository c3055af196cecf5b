"""Samples sent to the writer as a worker's encoded table: the same shards as one at a time."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.run import RunOptions, run_conversion
from mapdata.run.local import convert_one
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig, MapSample
from tests.fakes import CONFIG, FakeConverter, FakeTask

SPLIT = ("synthetic", "val")


def _shard_hashes(out: Path) -> list[str]:
    return [hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.glob("part-*"))]


def _write_one_by_one(out: Path, samples: list[MapSample], config: GTConfig) -> None:
    with CacheWriter(out, config, *SPLIT, shard_size=4) as writer:
        for sample in samples:
            writer.add(sample)


def test_tables_give_the_bytes_of_samples_added_one_by_one(tmp_path: Path) -> None:
    config = GTConfig()
    samples = synthetic_samples(15, config, samples_per_scene=5)
    _write_one_by_one(tmp_path / "one", samples, config)
    # Tables of uneven sizes across shard boundaries, one of them out of order, and samples
    # added one at a time in between.
    with CacheWriter(tmp_path / "tables", config, *SPLIT, shard_size=4) as writer:
        encode = writer.table_encoder().encode
        writer.add_table(encode(samples[0:3][::-1]))
        writer.add(samples[3])
        writer.add_table(encode(samples[4:13]))
        writer.add(samples[13])
        writer.add_table(encode(samples[14:]))
    summary = writer.close()
    assert (summary.written, summary.shards_written) == (15, 4)
    assert _shard_hashes(tmp_path / "tables") == _shard_hashes(tmp_path / "one")


def test_a_table_skips_cached_ids_and_refuses_an_id_twice(tmp_path: Path) -> None:
    config = GTConfig()
    samples = synthetic_samples(10, config, samples_per_scene=5)
    out = tmp_path / "c"
    _write_one_by_one(out, samples[:4], config)
    with CacheWriter(out, config, *SPLIT, shard_size=4) as writer:
        table = writer.table_encoder().encode(samples)
        writer.add_table(table)
        # 4..7 are in a shard by now (skipped again), 8 and 9 still buffered.
        with pytest.raises(InputError, match=rf"\[{samples[8].sample_id}\]: .*added twice"):
            writer.add_table(table)
    summary = writer.close()
    assert (summary.written, summary.skipped) == (6, 4 + 8)
    _write_one_by_one(tmp_path / "one", samples, config)
    assert _shard_hashes(out) == _shard_hashes(tmp_path / "one")


def test_the_encoder_refuses_what_the_writer_refuses_naming_the_sample(tmp_path: Path) -> None:
    config = GTConfig()
    good, bad = synthetic_samples(2, config, counts=(1, 0, 0))
    bad.instance_polyline = [bad.instance_polyline[0].astype("float64")]
    with CacheWriter(tmp_path / "c", config, *SPLIT) as writer:
        encoder = writer.table_encoder()
        with pytest.raises(InputError, match=rf"\[{bad.sample_id}\]: instance_polyline\[0\]"):
            encoder.encode([good, bad])
        with pytest.raises(InputError, match="added twice"):
            encoder.encode([good, good])
        with pytest.raises(InputError, match="both written and discarded"):
            encoder.encode([good], {good.sample_id})
        other = CacheWriter(tmp_path / "d", config, "synthetic", "train")
        with other, pytest.raises(ValueError, match="another dataset or split"):
            other.add_table(encoder.encode([good]))


def test_a_worker_sends_its_task_as_one_table_much_smaller_than_its_samples(
    tmp_path: Path,
) -> None:
    with CacheWriter(tmp_path / "c", CONFIG, "fake", "val") as writer:
        task = FakeTask("a", 6)
        raw = convert_one(FakeConverter(), task, frozenset())
        encoded = convert_one(FakeConverter(), task, frozenset(), writer.table_encoder())
    assert encoded.table is not None and encoded.table.num_rows == 5
    assert [type(r).__name__ for r in encoded.results] == ["Discard"]  # no MapSample
    assert any(isinstance(r, MapSample) and r.mask is not None for r in raw.results)
    assert len(pickle.dumps(encoded)) * 3 < len(pickle.dumps(raw))


def test_a_run_into_the_writer_gives_the_shards_of_samples_added_one_by_one(
    tmp_path: Path,
) -> None:
    tasks = [FakeTask(name, 5) for name in "cab"]
    with CacheWriter(tmp_path / "run", CONFIG, "fake", "val", shard_size=3) as sink:
        summary = run_conversion(tasks, FakeConverter(), sink, RunOptions(limit=10))
    assert (summary.written, sum(summary.discarded.values())) == (10, 3)
    converter = FakeConverter()
    samples = [
        r
        for task in sorted(tasks, key=lambda t: t.scene_id)
        for r in converter.convert_task(task, frozenset())
        if isinstance(r, MapSample)
    ][:10]
    with CacheWriter(tmp_path / "one", CONFIG, "fake", "val", shard_size=3) as writer:
        for sample in samples:
            writer.add(sample)
    assert _shard_hashes(tmp_path / "run") == _shard_hashes(tmp_path / "one")


def test_a_sample_the_encoder_refuses_fails_the_run_as_the_writer_did(tmp_path: Path) -> None:
    with CacheWriter(tmp_path / "c", CONFIG, "fake", "val") as writer:
        tasks = [FakeTask("a", 3, dataset="other")]
        with pytest.raises(InputError, match=r"\[a/000\]: sample is other/val, the cache fake/val"):
            run_conversion(tasks, FakeConverter(), writer, RunOptions())


def test_a_shard_that_fails_inside_a_table_loses_no_row(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = GTConfig()
    samples = synthetic_samples(11, config, samples_per_scene=11)
    real, calls = pq.write_table, []

    def second_fails(*args: object, **kwargs: object) -> None:
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        real(*args, **kwargs)

    monkeypatch.setattr(pq, "write_table", second_fails)
    writer = CacheWriter(tmp_path / "c", config, *SPLIT, shard_size=4)
    with pytest.raises(OSError, match="No space"):
        writer.add_table(writer.table_encoder().encode(samples))
    summary = writer.close()  # 7 rows still buffered: two shards, not one
    assert (summary.written, summary.total_samples, summary.shards_written) == (11, 11, 3)
    _write_one_by_one(tmp_path / "one", samples, config)
    assert _shard_hashes(tmp_path / "c") == _shard_hashes(tmp_path / "one")
