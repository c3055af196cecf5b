"""Scene-sequential batches for streaming models (StreamMapNet-style training).

Each scene's frames (in time order) are cut into segments of at most `segment_length`
consecutive frames; the segments of all scenes, shuffled per epoch, are laid end to end and
cut into G = batch_size * world_size contiguous chunks of T or T - 1 frames (T = ceil(F / G)).
Chunk c is batch slot c // world_size of rank c % world_size: at step t it reads its chunk's
t-th frame. So every slot walks forward in time through whole segments, one after the other,
every frame of the dataset is read exactly once per epoch by exactly one rank, and every rank
runs the same T steps. A segment cut by a chunk boundary continues in the next chunk as a new
segment. `first_in_segment(step)` flags the rows whose frame starts a segment: where a
streaming model resets its memory. In an epoch's last step the slots whose chunk holds T - 1
frames have nothing to read: that batch is shorter (empty on a rank where every slot's chunk
is short, which only happens when F mod G < world_size; `slots(step)` says which slot each
row is).

The plan is a pure function of (seed, epoch), so the flags and slots can be asked for any
step of the epoch while a DataLoader prefetches ahead.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np


def scene_runs(scene_ids: list[str] | np.ndarray, timestamps_ns: np.ndarray) -> list[np.ndarray]:
    """Dataset positions of each scene's frames in time order (ties: position), scenes sorted
    by id."""
    if len(scene_ids) == 0:
        return []
    _, codes = np.unique(np.asarray(scene_ids, dtype=object), return_inverse=True)
    positions = np.arange(len(codes))
    order = np.lexsort((positions, np.asarray(timestamps_ns, np.int64), codes))
    cuts = np.flatnonzero(np.diff(codes[order])) + 1
    return np.split(order, cuts)


@dataclass(frozen=True)
class _Plan:
    """One epoch: every slot's frames end to end, flags, and each chunk's start and size."""

    frames: np.ndarray  # int64 [F]: dataset positions
    first: np.ndarray  # bool [F]: the frame starts a segment
    chunk_start: np.ndarray  # int64 [G]
    chunk_size: np.ndarray  # int64 [G]


class SequenceSampler:
    """Batches (lists of dataset positions) of one rank for scene-sequential training.

    `dataset` is a `MapDataset`, a `MapCache`, or anything with `scene_ids` and
    `timestamps_ns` (or a `.cache` that has them). Iterating yields the current epoch's
    `len(self)` batches (use it as a DataLoader `batch_sampler`); `set_epoch(e)` picks the
    epoch. `shuffle` shuffles the segment order and, per scene, where its first segment ends
    (1 .. segment_length frames), from `seed` and the epoch; without it segments start at each
    scene's first frame and follow in scene-id order.
    """

    def __init__(
        self,
        dataset: Any,
        batch_size: int,
        segment_length: int,
        shuffle: bool = True,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        for name, value in (
            ("batch_size", batch_size),
            ("segment_length", segment_length),
            ("world_size", world_size),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"SequenceSampler: {name} must be an int >= 1, got {value!r}")
        if not 0 <= rank < world_size:
            raise ValueError(f"SequenceSampler: rank {rank} outside world size {world_size}")
        index = getattr(dataset, "cache", dataset)
        self._runs = scene_runs(index.scene_ids, np.asarray(index.timestamps_ns))
        self.num_frames = sum(len(run) for run in self._runs)
        if self.num_frames == 0:
            raise ValueError("SequenceSampler: the dataset is empty")
        self.batch_size = batch_size
        self.segment_length = segment_length
        self.shuffle = shuffle
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.epoch = 0
        self._cached: tuple[int, _Plan] | None = None

    def set_epoch(self, epoch: int) -> None:
        """The epoch whose plan `__iter__`, `first_in_segment` and `slots` give."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        """Steps per epoch, the same on every rank: ceil(frames / (batch_size * world_size))."""
        return -(-self.num_frames // (self.batch_size * self.world_size))

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(len(self)):
            yield self.indices(step)

    def indices(self, step: int) -> list[int]:
        """This rank's dataset positions at `step` of the current epoch."""
        return [int(p) for p in self._plan(self.epoch).frames[self._rows(step)]]

    def first_in_segment(self, step: int) -> list[bool]:
        """Per row of `indices(step)`: whether its frame starts a segment."""
        return [bool(f) for f in self._plan(self.epoch).first[self._rows(step)]]

    def slots(self, step: int) -> list[int]:
        """Per row of `indices(step)`: its batch slot (0 .. batch_size - 1) on this rank."""
        plan = self._plan(self.epoch)
        local = np.arange(self.batch_size)
        chunks = local * self.world_size + self.rank
        return [int(b) for b in local[step < plan.chunk_size[chunks]]]

    def at_step(self, global_step: int) -> list[int]:
        """Positions at a step counted across epochs (epoch = global_step // len(self)): the
        trainer's resumable stream; sets the epoch."""
        epoch, step = divmod(int(global_step), len(self))
        self.set_epoch(epoch)
        return self.indices(step)

    # -- the plan --------------------------------------------------------------------------

    def _rows(self, step: int) -> np.ndarray:
        if not 0 <= step < len(self):
            raise IndexError(f"step {step} outside the epoch's {len(self)} steps")
        plan = self._plan(self.epoch)
        chunks = np.arange(self.batch_size) * self.world_size + self.rank
        live = step < plan.chunk_size[chunks]
        return plan.chunk_start[chunks[live]] + step

    def _plan(self, epoch: int) -> _Plan:
        if self._cached is not None and self._cached[0] == epoch:
            return self._cached[1]
        segments = self._segments(epoch)
        frames = np.concatenate(segments)
        first = np.zeros(len(frames), bool)
        first[np.cumsum([0] + [len(s) for s in segments[:-1]])] = True
        slots = self.batch_size * self.world_size
        steps = len(self)
        full = self.num_frames - (steps - 1) * slots  # chunks of `steps` frames, the rest one less
        chunk_size = np.where(np.arange(slots) < full, steps, steps - 1).astype(np.int64)
        chunk_start = np.cumsum(chunk_size) - chunk_size
        first[chunk_start[chunk_size > 0]] = True  # a cut segment goes on as a new one
        plan = _Plan(frames, first, chunk_start, chunk_size)
        self._cached = (epoch, plan)
        return plan

    def _segments(self, epoch: int) -> list[np.ndarray]:
        rng = np.random.default_rng([self.seed, epoch]) if self.shuffle else None
        length = self.segment_length
        segments: list[np.ndarray] = []
        for run in self._runs:
            head = length if rng is None else int(rng.integers(1, length + 1))
            cuts = np.arange(head, len(run), length)
            segments.extend(np.split(run, cuts))
        if rng is not None:
            segments = [segments[i] for i in rng.permutation(len(segments))]
        return segments
