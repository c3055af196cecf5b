"""Parquet shard cache: writer, manifest, reader, torch dataset.

Dataset-agnostic: a dataset is a name and a set of source options (`mapdata.cache.identity`)
that the cache records and compares but never interprets; no devkit is imported here.

`mapdata.cache.torch` (MapDataset, collate_samples) is imported on its own, so that reading a
cache never needs torch.
"""

from mapdata.cache.manifest import Manifest, ShardInfo, shard_file_name
from mapdata.cache.reader import MapCache
from mapdata.cache.shards import write_shard
from mapdata.cache.verify import VerifyReport, verify_cache
from mapdata.cache.writer import CacheWriter, WriteSummary

__all__ = [
    "CacheWriter",
    "Manifest",
    "MapCache",
    "ShardInfo",
    "VerifyReport",
    "WriteSummary",
    "shard_file_name",
    "verify_cache",
    "write_shard",
]
