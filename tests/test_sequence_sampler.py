"""SequenceSampler: every frame once per epoch across ranks, slots walk scenes forward."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata import SequenceSampler


@dataclass
class Index:
    """What the sampler reads of a dataset: scene id and timestamp per position."""

    scene_ids: list[str]
    timestamps_ns: np.ndarray


def shuffled_index(lengths: list[int], seed: int) -> Index:
    """Scenes of these lengths, rows in a random order (the sampler must sort them)."""
    scene_ids = [f"scene-{s:03d}" for s, n in enumerate(lengths) for _ in range(n)]
    stamps = np.array([1000 * t for n in lengths for t in range(n)], np.int64)
    order = np.random.default_rng(seed).permutation(len(scene_ids))
    return Index([scene_ids[i] for i in order], stamps[order])


def walk(index: Index, sampler_args: dict, world_size: int, epoch: int = 0) -> list[list[tuple]]:
    """Per global slot, (position, first_in_segment) in step order, over every rank."""
    batch_size = sampler_args["batch_size"]
    slots: list[list[tuple]] = [[] for _ in range(batch_size * world_size)]
    steps = set()
    for rank in range(world_size):
        sampler = SequenceSampler(index, rank=rank, world_size=world_size, **sampler_args)
        sampler.set_epoch(epoch)
        steps.add(len(sampler))
        batches = list(sampler)
        assert len(batches) == len(sampler)
        for step, batch in enumerate(batches):
            flags = sampler.first_in_segment(step)
            local = sampler.slots(step)
            assert len(flags) == len(local) == len(batch) <= batch_size
            for position, flag, slot in zip(batch, flags, local, strict=True):
                slots[slot * world_size + rank].append((position, flag))
    assert len(steps) == 1  # every rank runs the same number of steps
    return slots


@settings(max_examples=60, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 30), min_size=1, max_size=8),
    batch_size=st.integers(1, 5),
    world_size=st.integers(1, 4),
    segment_length=st.integers(1, 12),
    shuffle=st.booleans(),
    seed=st.integers(0, 2**16),
    epoch=st.integers(0, 3),
)
def test_every_frame_once_and_forward_in_time(
    lengths: list[int],
    batch_size: int,
    world_size: int,
    segment_length: int,
    shuffle: bool,
    seed: int,
    epoch: int,
) -> None:
    index = shuffled_index(lengths, seed)
    args = {
        "batch_size": batch_size,
        "segment_length": segment_length,
        "shuffle": shuffle,
        "seed": seed,
    }
    slots = walk(index, args, world_size, epoch)
    seen = [position for slot in slots for position, _ in slot]
    assert sorted(seen) == list(range(len(index.scene_ids)))  # none twice, none missed
    for slot in slots:
        run = 0
        for k, (position, first) in enumerate(slot):
            if k == 0:
                assert first
            if not first:
                previous = slot[k - 1][0]
                # The next frame of the same scene: same scene, the following timestamp.
                assert index.scene_ids[position] == index.scene_ids[previous]
                assert index.timestamps_ns[position] == index.timestamps_ns[previous] + 1000
            run = 1 if first else run + 1
            assert run <= segment_length


def test_segments_start_at_scene_starts_without_shuffle() -> None:
    index = Index(["a"] * 5 + ["b"] * 3, np.array([0, 1, 2, 3, 4, 0, 1, 2]) * 1000)
    sampler = SequenceSampler(index, batch_size=1, segment_length=2, shuffle=False)
    assert list(sampler) == [[p] for p in range(8)]
    flags = [sampler.first_in_segment(step)[0] for step in range(8)]
    assert flags == [True, False, True, False, True, True, False, True]


def test_deterministic_for_a_seed_and_epoch_dependent() -> None:
    index = shuffled_index([17, 9, 23, 4], seed=3)
    args = {"batch_size": 3, "segment_length": 5, "seed": 11}
    a, b = SequenceSampler(index, **args), SequenceSampler(index, **args)
    assert list(a) == list(b)
    first = list(a)
    a.set_epoch(1)
    assert list(a) != first
    assert a.at_step(len(a) + 2) == a.indices(2) and a.epoch == 1
    other = SequenceSampler(index, **{**args, "seed": 12})
    assert list(other) != first


def test_walk_helper_sees_equal_steps_on_every_rank() -> None:
    index = shuffled_index([7, 5, 11], seed=0)
    slots = walk(index, {"batch_size": 2, "segment_length": 3, "seed": 0}, world_size=3)
    assert sum(len(s) for s in slots) == 23


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"batch_size": 0, "segment_length": 2}, "batch_size"),
        ({"batch_size": 2, "segment_length": 0}, "segment_length"),
        ({"batch_size": 2, "segment_length": 2, "rank": 2, "world_size": 2}, "rank 2"),
    ],
)
def test_bad_arguments(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SequenceSampler(shuffled_index([3], 0), **kwargs)


def test_empty_dataset_is_refused() -> None:
    with pytest.raises(ValueError, match="empty"):
        SequenceSampler(Index([], np.zeros(0, np.int64)), batch_size=1, segment_length=1)
