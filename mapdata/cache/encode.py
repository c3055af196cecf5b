"""`TableEncoder`: a task's samples checked and turned into shard rows where they are made.

A conversion worker encodes its task's samples into one Arrow table of the shard schema and
sends that to the writer (`CacheWriter.add_table`) instead of the MapSamples: a table pickles
in a few large buffers (the mask bit-packed) where a MapSample is dozens of small arrays and
its full-size uint8 mask, and the schema checks and the column building run in the workers,
not in the one process that writes. The shards' bytes are the same either way.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import pyarrow as pa

from mapdata.cache.schema import check_sample, samples_to_table
from mapdata.errors import InputError
from mapdata.types import GTConfig, MapSample


@dataclass(frozen=True)
class TableEncoder:
    """Encodes samples for the cache at `where` (dataset/split/config); picklable."""

    config: GTConfig
    dataset: str
    split: str
    where: str

    def encode(self, samples: Sequence[MapSample], discarded: Collection[str] = ()) -> pa.Table:
        """The samples as shard rows, in the order given, after the checks `CacheWriter.add`
        makes of each (schema, dataset/split, an id twice) and the one `discard` makes (an id
        both written and in `discarded`); InputError naming the cache and the sample."""
        seen: set[str] = set()
        for sample in samples:
            if sample.sample_id in seen:
                raise InputError(self.where, sample.sample_id, "sample added twice in one run")
            if sample.sample_id in discarded:
                raise InputError(
                    self.where, sample.sample_id, "sample is both written and discarded"
                )
            if (sample.dataset, sample.split) != (self.dataset, self.split):
                raise InputError(
                    self.where,
                    sample.sample_id,
                    f"sample is {sample.dataset}/{sample.split}, the cache "
                    f"{self.dataset}/{self.split}",
                )
            check_sample(sample, self.config, self.where)
            seen.add(sample.sample_id)
        return samples_to_table(samples, self.config)
