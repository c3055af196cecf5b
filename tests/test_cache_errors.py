"""Bad caches fail loudly, naming the file: truncated, corrupt, missing, newer, edited."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.schema import FORMAT_VERSION
from mapdata.cache.verify import verify_cache
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.synthetic.cache_samples import synthetic_samples
from mapdata.types import GTConfig


@pytest.fixture
def cache_dir(tmp_path: Path) -> Path:
    config = GTConfig()
    out = tmp_path / "c"
    with CacheWriter(out, config, "synthetic", "val", shard_size=6, row_group_size=2) as writer:
        for sample in synthetic_samples(12, config, counts=(3, 1, 2)):
            writer.add(sample)
    return out


def _shard(cache_dir: Path, index: int = 1) -> Path:
    return cache_dir / f"part-{index:05d}.parquet"


def test_truncated_shard_names_the_file(cache_dir: Path) -> None:
    shard = _shard(cache_dir)
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=re.escape(str(shard)) + ".*truncated or corrupt"):
        MapCache(cache_dir)
    report = verify_cache(cache_dir)
    assert any(str(shard) in p and "sha256" in p for p in report.problems)


def test_corrupt_footer_names_the_file(cache_dir: Path) -> None:
    shard = _shard(cache_dir)
    data = bytearray(shard.read_bytes())
    data[-12:-4] = b"\xff" * 8  # footer length and the end of the footer itself
    shard.write_bytes(bytes(data))
    with pytest.raises(InputError, match=re.escape(str(shard))):
        MapCache(cache_dir)


def test_corrupt_data_page_is_caught_by_page_checksums(cache_dir: Path) -> None:
    shard = _shard(cache_dir, 0)
    data = bytearray(shard.read_bytes())
    # Flip bytes well inside the column data (the footer and the index columns are intact).
    middle = len(data) // 2
    data[middle : middle + 16] = bytes(b ^ 0x5A for b in data[middle : middle + 16])
    shard.write_bytes(bytes(data))
    report = verify_cache(cache_dir)
    assert not report.ok
    assert all(str(shard) in p for p in report.problems)
    with pytest.raises(InputError, match=re.escape(str(shard))):
        cache = MapCache(cache_dir, with_mask=True)
        list(cache)


def test_missing_shard_names_the_file(cache_dir: Path) -> None:
    _shard(cache_dir).unlink()
    with pytest.raises(InputError, match=r"part-00001\.parquet.*missing"):
        MapCache(cache_dir)
    with pytest.raises(InputError, match=r"part-00001\.parquet.*missing"):
        CacheWriter(cache_dir, GTConfig(), "synthetic", "val")
    assert any("missing" in p for p in verify_cache(cache_dir).problems)


def _edit_manifest(cache_dir: Path, **changes: object) -> None:
    path = cache_dir / "manifest.json"
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


def test_newer_manifest_format_is_refused(cache_dir: Path) -> None:
    _edit_manifest(cache_dir, format_version=FORMAT_VERSION + 1)
    with pytest.raises(InputError, match=r"manifest\.json.*newer than this mapdata"):
        MapCache(cache_dir)


def test_edited_config_and_row_counts_are_refused(cache_dir: Path) -> None:
    manifest = json.loads((cache_dir / "manifest.json").read_text())
    config = dict(manifest["config"], thickness=9)
    _edit_manifest(cache_dir, config=config)
    with pytest.raises(InputError, match="config_hash does not match"):
        MapCache(cache_dir)
    shards = [dict(s) for s in manifest["shards"]]
    shards[0]["num_rows"] += 1
    _edit_manifest(cache_dir, config=manifest["config"], shards=shards, num_samples=13)
    with pytest.raises(InputError, match=r"part-00000\.parquet.*7"):
        MapCache(cache_dir)


def test_not_a_cache(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"no manifest\.json"):
        MapCache(tmp_path)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(InputError, match="unreadable manifest"):
        MapCache(tmp_path)


def test_shards_without_manifest_are_not_adopted(cache_dir: Path) -> None:
    (cache_dir / "manifest.json").unlink()
    with pytest.raises(InputError, match=r"no manifest\.json"):
        CacheWriter(cache_dir, GTConfig(), "synthetic", "val")


def test_shard_names_outside_the_pattern_are_refused(cache_dir: Path) -> None:
    manifest = json.loads((cache_dir / "manifest.json").read_text())
    shards = [dict(s) for s in manifest["shards"]]
    shards[1]["file"] = "../elsewhere.parquet"
    _edit_manifest(cache_dir, shards=shards)
    with pytest.raises(InputError, match=r"'\.\./elsewhere\.parquet' is not part-NNNNN"):
        MapCache(cache_dir)
