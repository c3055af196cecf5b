"""`CacheWriter`: the single-process writer that owns a cache directory and its manifest.

It buffers samples (one at a time, `add`, or as a worker's encoded table, `add_table`) into
shards (`mapdata.cache.shards.write_table_shard`), resumes (`done_ids`),
guards the cache's identity (GTConfig and source options, `mapdata.cache.identity`), records
discards, and holds a lock so that two writers never share a directory. Each flush is a
transaction: whatever exception lands at any of its writes, fsyncs or renames, the shard is
either listed once in the manifest or not at all, and its buffer is kept until it is listed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np
import pyarrow as pa

import mapdata
from mapdata.cache.directory import cache_files, done_ids_by_scene, remove_unlisted_files
from mapdata.cache.encode import TableEncoder
from mapdata.cache.identity import SourceValue, check_source_options
from mapdata.cache.manifest import MANIFEST_NAME, Manifest, shard_file_name, shard_index
from mapdata.cache.schema import cache_schema, check_sample, samples_to_table
from mapdata.cache.shards import DEFAULT_ROW_GROUP_SIZE, shard_tmp_path, write_table_shard
from mapdata.errors import InputError
from mapdata.types import Discard, GTConfig, MapSample

DEFAULT_SHARD_SIZE = 2000
LOCK_NAME = ".lock"


def default_versions() -> dict[str, str]:
    """Versions of the libraries that shape the GT, recorded in the manifest."""
    import cv2
    import shapely

    return {
        "numpy": np.__version__,
        "shapely": shapely.__version__,
        "pyarrow": pa.__version__,
        "opencv": cv2.__version__,
    }


@dataclass(frozen=True)
class WriteSummary:
    """What a writer did in this run, and what the cache holds now."""

    written: int
    skipped: int
    discarded: dict[str, int]
    shards_written: int
    total_samples: int
    total_discarded: dict[str, int]
    removed_files: list[str] = field(default_factory=list)


class CacheWriter:
    """Buffer samples into shards of `shard_size` rows under `out_dir`; resumable.

    Use as a context manager. On resume (same config and `source_options`), `done_ids` are
    the sample ids already in complete shards: `add` skips them (counted as skipped). A run
    killed at any moment loses at most the shard in progress. `source_options` (the converter
    options besides GTConfig that change which samples exist or what they hold, by CLI flag
    name without dashes) are recorded in the manifest and must match on resume.
    `dataset_root` (the folder the samples' file paths are relative to) is recorded as
    metadata (absolute; a resume from another root records the new one).
    """

    def __init__(
        self,
        out_dir: str | Path,
        config: GTConfig,
        dataset: str,
        split: str,
        *,
        overwrite: bool = False,
        shard_size: int = DEFAULT_SHARD_SIZE,
        versions: dict[str, str] | None = None,
        row_group_size: int = DEFAULT_ROW_GROUP_SIZE,
        source_options: Mapping[str, SourceValue] | None = None,
        dataset_root: str | Path | None = None,
    ) -> None:
        if shard_size < 1 or row_group_size < 1:
            raise ValueError("shard_size and row_group_size must be >= 1")
        self.out_dir = Path(out_dir)
        self.config = config
        self.dataset = dataset
        self.split = split
        self.shard_size = shard_size
        self.row_group_size = row_group_size
        self._manifest_path = self.out_dir / MANIFEST_NAME
        # The buffer, in arrival order: rows already in tables, then samples not yet in one
        # (made into a table when a shard is written or a table arrives after them).
        self._tables: list[pa.Table] = []
        self._samples: list[MapSample] = []
        self._buffer_ids: list[str] = []
        self._buffer_scenes: list[str] = []
        self._buffer_id_set: set[str] = set()
        self._written = 0
        self._skipped = 0
        self._shards_written = 0
        self._run_discards: dict[str, str] = {}
        self._closed = False
        self._removed: list[str] = []
        self.out_dir.mkdir(parents=True, exist_ok=True)
        options = check_source_options(source_options, self.out_dir)
        self._lock = self._acquire_lock()
        try:
            self._manifest = self._open_manifest(overwrite, versions, options)
            self._done_by_scene = done_ids_by_scene(self.out_dir, self._manifest)
        except BaseException:
            self._release_lock()
            raise
        self._done: set[str] = set().union(*self._done_by_scene.values())
        if dataset_root is not None:  # metadata, not identity: this run's root wins
            self._manifest.dataset_root = str(Path(dataset_root).resolve())

    # -- opening ---------------------------------------------------------------------------

    def _acquire_lock(self) -> IO[str]:
        handle = open(self.out_dir / LOCK_NAME, "a", encoding="utf-8")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise InputError(
                self.out_dir, None, "another writer is using this cache directory"
            ) from None
        return handle

    def _release_lock(self) -> None:
        with contextlib.suppress(OSError):
            fcntl.flock(self._lock, fcntl.LOCK_UN)
        self._lock.close()

    def _remove(self, paths: Sequence[Path]) -> None:
        for path in paths:
            path.unlink()
            self._removed.append(path.name)

    def _open_manifest(
        self,
        overwrite: bool,
        versions: dict[str, str] | None,
        source_options: dict[str, SourceValue],
    ) -> Manifest:
        fresh = Manifest(
            dataset=self.dataset,
            split=self.split,
            config=self.config,
            library_version=mapdata.__version__,
            versions={**default_versions(), **(versions or {})},
            source_options=source_options,
        )
        exists = self._manifest_path.exists()
        if overwrite:
            self._remove(cache_files(self.out_dir))
            fresh.save(self._manifest_path)
            return fresh
        if not exists:
            stray = [p for p in cache_files(self.out_dir) if shard_index(p.name) is not None]
            if stray:
                raise InputError(
                    self.out_dir,
                    None,
                    f"shard files ({stray[0].name}, ...) but no manifest.json: not a cache this "
                    "writer made; rerun with --overwrite (overwrite=True) to replace them",
                )
            self._remove(cache_files(self.out_dir))
            fresh.save(self._manifest_path)
            return fresh
        manifest = Manifest.load(self._manifest_path)
        manifest.check_same_run(
            self.config, self.dataset, self.split, self._manifest_path, source_options
        )
        self._removed.extend(remove_unlisted_files(self.out_dir, manifest))
        return manifest

    # -- public API ------------------------------------------------------------------------

    @property
    def done_ids(self) -> frozenset[str]:
        """Sample ids in complete shards (and shards written by this writer so far)."""
        return frozenset(self._done)

    def done_ids_for_scene(self, scene_id: str) -> frozenset[str]:
        return frozenset(self._done_by_scene.get(scene_id, ()))

    @property
    def manifest(self) -> Manifest:
        return self._manifest

    def add(self, sample: MapSample) -> None:
        """Buffer one sample (checked against the schema); skip it if already cached."""
        self._check_open()
        if sample.sample_id in self._done:
            self._skipped += 1
            return
        if sample.sample_id in self._buffer_id_set:
            raise InputError(self.out_dir, sample.sample_id, "sample added twice in one run")
        if (sample.dataset, sample.split) != (self.dataset, self.split):
            raise InputError(
                self.out_dir,
                sample.sample_id,
                f"sample is {sample.dataset}/{sample.split}, the cache {self.dataset}/{self.split}",
            )
        check_sample(sample, self.config, self.out_dir)
        self._samples.append(sample)
        self._buffer_row(sample.sample_id, sample.scene_id)
        if len(self._buffer_ids) >= self.shard_size:
            self.flush()

    def table_encoder(self) -> TableEncoder:
        """What a worker turns its samples into rows for `add_table` with (picklable)."""
        return TableEncoder(self.config, self.dataset, self.split, str(self.out_dir))

    def add_table(self, table: pa.Table) -> None:
        """Buffer the rows `table_encoder().encode(samples)` made (samples it checked), in
        order, as `add` would each sample: ids already cached are skipped, an id already
        buffered is an error, a shard is written at every `shard_size` rows."""
        self._check_open()
        if not table.schema.equals(cache_schema(self.config)):
            raise ValueError(f"{self.out_dir}: add_table needs rows of this cache's schema")
        ids = table.column("sample_id").to_pylist()
        if {*table.column("dataset").unique().to_pylist()} - {self.dataset} or {
            *table.column("split").unique().to_pylist()
        } - {self.split}:
            raise ValueError(f"{self.out_dir}: add_table got rows of another dataset or split")
        new = [i for i, sample_id in enumerate(ids) if sample_id not in self._done]
        self._skipped += len(ids) - len(new)
        if len(new) < len(ids):
            table, ids = table.take(new), [ids[i] for i in new]
        twice = next((i for i in ids if i in self._buffer_id_set), None)
        if twice is not None:
            raise InputError(self.out_dir, twice, "sample added twice in one run")
        if not ids:
            return
        self._tables.extend(self._samples_as_tables())
        self._tables.append(table)
        for sample_id, scene_id in zip(ids, table.column("scene_id").to_pylist(), strict=True):
            self._buffer_row(sample_id, scene_id)
        while len(self._buffer_ids) >= self.shard_size:
            self.flush()

    def _buffer_row(self, sample_id: str, scene_id: str) -> None:
        self._buffer_ids.append(sample_id)
        self._buffer_scenes.append(scene_id)
        self._buffer_id_set.add(sample_id)

    def _samples_as_tables(self) -> list[pa.Table]:
        """The buffered samples not yet in a table, as one (they leave `_samples`)."""
        if not self._samples:
            return []
        table = samples_to_table(self._samples, self.config)
        self._samples = []
        return [table]

    def discard(self, d: Discard) -> None:
        """Record a discarded frame (per sample id, so a rerun never counts it twice)."""
        self._check_open()
        if d.sample_id in self._done or d.sample_id in self._buffer_id_set:
            raise InputError(self.out_dir, d.sample_id, "sample is both written and discarded")
        self._run_discards[d.sample_id] = d.reason
        self._manifest.discards[d.sample_id] = d.reason

    def flush(self) -> None:
        """Write the buffered samples (the first `shard_size` of them) as one shard and list
        it in the manifest.

        A transaction: if anything raises, the shard counts as written exactly when the
        manifest on disk lists it; otherwise its files are removed and the buffer is kept (so
        `close` or a rerun writes it again, under the same name).
        """
        self._check_open()
        if not self._buffer_ids:
            return
        self._tables.extend(self._samples_as_tables())
        buffered = self._tables[0] if len(self._tables) == 1 else pa.concat_tables(self._tables)
        self._tables = [buffered]
        count = min(len(self._buffer_ids), self.shard_size)
        path = self.out_dir / shard_file_name(self._manifest.next_shard_index())
        try:
            info = write_table_shard(path, buffered.slice(0, count), self.row_group_size)
        except BaseException:
            self._remove_unlisted_shard(path)
            raise
        listed = dataclasses.replace(self._manifest, shards=[*self._manifest.shards, info])
        try:
            listed.save(self._manifest_path)
        except BaseException:
            if self._listed_on_disk(path.name):
                self._commit(listed, count)
            else:
                self._remove_unlisted_shard(path)
            raise
        self._commit(listed, count)

    def _listed_on_disk(self, file_name: str) -> bool:
        """Whether the manifest on disk lists `file_name` (its save got as far as the rename)."""
        try:
            on_disk = Manifest.load(self._manifest_path)
        except InputError:
            return False
        return any(shard.file == file_name for shard in on_disk.shards)

    def _remove_unlisted_shard(self, path: Path) -> None:
        """Best effort: the files of a shard that failed before being listed (a rerun removes
        whatever is left)."""
        for leftover in (path, shard_tmp_path(path), shard_tmp_path(self._manifest_path)):
            with contextlib.suppress(OSError):
                leftover.unlink(missing_ok=True)

    def _commit(self, manifest: Manifest, count: int) -> None:
        """The first `count` buffered rows are listed in `manifest` (saved): done, and out of
        the buffer (whose rows are all in `_tables[0]` by now)."""
        self._manifest = manifest
        for sample_id, scene_id in zip(
            self._buffer_ids[:count], self._buffer_scenes[:count], strict=True
        ):
            self._done.add(sample_id)
            self._done_by_scene.setdefault(scene_id, set()).add(sample_id)
            self._buffer_id_set.discard(sample_id)
        self._written += count
        self._shards_written += 1
        rest = self._tables[0].slice(count)
        self._tables = [rest] if rest.num_rows else []
        del self._buffer_ids[:count], self._buffer_scenes[:count]

    def close(self) -> WriteSummary:
        """Flush what is buffered (the last partial shard; more than one shard's rows when a
        flush inside `add_table` failed), save the manifest, release the directory."""
        if not self._closed:
            try:
                while self._buffer_ids:
                    self.flush()
                self._manifest.save(self._manifest_path)
            finally:
                self._closed = True
                self._release_lock()
        counts: dict[str, int] = {}
        for reason in self._run_discards.values():
            counts[reason] = counts.get(reason, 0) + 1
        return WriteSummary(
            written=self._written,
            skipped=self._skipped,
            discarded=dict(sorted(counts.items())),
            shards_written=self._shards_written,
            total_samples=self._manifest.num_samples,
            total_discarded=self._manifest.discarded,
            removed_files=list(self._removed),
        )

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"CacheWriter for {self.out_dir} is closed")

    def __enter__(self) -> CacheWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        # Buffered samples are complete and checked: keep them even when the caller failed.
        self.close()
