"""train_mapgr --sequential: the trainer reads SequenceSampler's stream, epochs end to end."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mapdata import SequenceSampler
from mapdata.cli import train_mapgr
from mapdata.mapgr.data import CacheData
from mapdata.mapgr.train import _step_sampler, train


def parse(*extra: str) -> Any:
    args = train_mapgr._parser().parse_args(["--data", "d", "--out", "o", *extra])
    return train_mapgr.config_from_args(args)


def test_cli_option_sets_the_segment_length() -> None:
    assert parse().sequential == 0
    assert parse("--sequential").sequential == train_mapgr.SEQUENTIAL_SEGMENT_LENGTH
    assert parse("--sequential", "4").sequential == 4
    with pytest.raises(ValueError, match="sequential"):
        parse("--sequential", "-1")


def test_steps_read_the_sequence_sampler_stream(mapgr_cache: Path, tiny_run: Any) -> None:
    data = CacheData(mapgr_cache)
    config = tiny_run(mapgr_cache, "unused", sequential=3)
    stream = _step_sampler(config, data, rank=0, world_size=1)
    expected = SequenceSampler(data.dataset, config.batch_size, 3, True, config.seed)
    steps = len(expected)
    for step in range(steps + 2):  # into the second epoch
        expected.set_epoch(step // steps)
        assert stream(step) == expected.indices(step % steps)
    shuffled = _step_sampler(tiny_run(mapgr_cache, "unused"), data, rank=0, world_size=1)
    assert [shuffled(s) for s in range(steps)] != [stream(s) for s in range(steps)]


@pytest.mark.slow
def test_sequential_training_runs(mapgr_cache: Path, tmp_path: Path, tiny_run: Any) -> None:
    result = train(tiny_run(mapgr_cache, tmp_path / "run", sequential=2, steps=3))
    assert result.steps == 3


def test_no_rank_trains_on_an_empty_batch(mapgr_cache: Path, tiny_run: Any) -> None:
    """5 frames, 2 ranks of batch 2: the last step has one frame, on rank 0 only."""
    index = SimpleNamespace(scene_ids=["a"] * 3 + ["b"] * 2, timestamps_ns=np.arange(5))
    data = SimpleNamespace(dataset=index)
    config = tiny_run(mapgr_cache, "unused", sequential=2, batch_size=2)
    last = [SequenceSampler(index, 2, 2, True, config.seed, r, 2).indices(1) for r in (0, 1)]
    assert sorted(len(b) for b in last) == [0, 1]
    for rank in (0, 1):
        stream = _step_sampler(config, data, rank, 2)  # type: ignore[arg-type]
        assert all(stream(step) for step in range(6))
