"""`evaluate_map --by-leakage`: AP of leaking and non-leaking samples equals evaluating the
two subsets as caches of their own; a cache without nearest_train_m exits 2 first."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mapdata.cache.writer import CacheWriter
from mapdata.cli.evaluate_map import main
from mapdata.eval.predictions import write_predictions
from mapdata.types import GTConfig, MapSample
from tests.eval_jobs import noisy_predictions, write_job_cache

CONFIG = GTConfig()
# Per sample, by hand: below 5 m leaks; exactly 5 m, more, and +inf (no training sample in
# the city) do not.
DISTANCES = [0.0, 1.5, 7.0, 4.99, 5.0, math.inf, 12.0, 0.3, 30.0, 2.0, 6.5, 4.0]


def write_subset(directory: Path, samples: list[MapSample]) -> Path:
    with CacheWriter(directory, CONFIG, "synthetic", "val", shard_size=5) as writer:
        for sample in samples:
            writer.add(sample)
    return directory


def evaluate_json(cache: Path, pred: dict, out: Path, *options: str) -> dict:
    write_predictions(out.with_suffix(".parquet"), pred)
    argv = ["--gt", str(cache), "--pred", str(out.with_suffix(".parquet")), "--json", str(out)]
    assert main([*argv, *options]) == 0
    return json.loads(out.read_text())


@pytest.mark.parametrize("protocol", ["maptr", "streammapnet"])
def test_by_leakage_equals_the_two_subsets_evaluated_alone(tmp_path: Path, protocol: str) -> None:
    samples = write_job_cache(tmp_path / "all", CONFIG, nearest_train_m=DISTANCES)
    pred = noisy_predictions(samples)
    options = ("--protocol", protocol)
    whole = evaluate_json(tmp_path / "all", pred, tmp_path / "all.json", "--by-leakage", *options)
    by_leakage = whole.pop("by_leakage")
    leaking = [s for s, d in zip(samples, DISTANCES, strict=True) if d < 5.0]
    rest = [s for s, d in zip(samples, DISTANCES, strict=True) if d >= 5.0]
    assert by_leakage["num_samples"] == {"leaking": 6, "non_leaking": 6}
    assert by_leakage["leak_distance_m"] == 5.0
    for name, part in (("leaking", leaking), ("non_leaking", rest)):
        alone = evaluate_json(
            write_subset(tmp_path / name, part),
            {s.sample_id: pred[s.sample_id] for s in part},
            tmp_path / f"{name}.json",
            *options,
        )
        alone.pop("protocol")
        assert by_leakage[name] == alone
    # The whole is still the whole: same as without --by-leakage.
    plain = evaluate_json(tmp_path / "all", pred, tmp_path / "plain.json", *options)
    assert whole == plain
    assert by_leakage["leaking"]["ap"] != by_leakage["non_leaking"]["ap"]


def test_leak_distance_moves_the_border_and_an_empty_part_is_null(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    samples = write_job_cache(tmp_path / "all", CONFIG, nearest_train_m=DISTANCES)
    pred = noisy_predictions(samples)
    wide = evaluate_json(
        tmp_path / "all", pred, tmp_path / "w.json", "--by-leakage", "--leak-distance", "6.6"
    )["by_leakage"]
    assert wide["num_samples"] == {"leaking": 8, "non_leaking": 4}
    near = write_job_cache(tmp_path / "near", CONFIG, nearest_train_m=[0.5] * 12)
    all_leak = evaluate_json(
        tmp_path / "near", noisy_predictions(near), tmp_path / "n.json", "--by-leakage"
    )["by_leakage"]
    assert all_leak["non_leaking"] is None and all_leak["leaking"]["num_samples"] == 12
    assert "non_leaking (nearest_train_m >= 5 m, 0 samples): no samples" in capsys.readouterr().out


def test_a_cache_without_nearest_train_m_exits_2_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    write_job_cache(tmp_path / "c", CONFIG, nearest_train_m=[*DISTANCES[:-1], None])
    # No predictions file at all: the leakage check comes first.
    argv = ["--gt", str(tmp_path / "c"), "--pred", str(tmp_path / "none.parquet")]
    assert main([*argv, "--by-leakage"]) == 2
    err = capsys.readouterr().err
    assert "1 of 12 selected samples have no nearest_train_m" in err
    assert "--nearest-train" in err and "Traceback" not in err
    write_job_cache(tmp_path / "old", CONFIG)  # never recorded
    assert main(["--gt", str(tmp_path / "old"), "--pred", "x.parquet", "--by-leakage"]) == 2
    assert "12 of 12 selected samples" in capsys.readouterr().err


@pytest.mark.parametrize("bad", ["0", "-1", "inf", "nan"])
def test_a_bad_leak_distance_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, bad: str
) -> None:
    argv = ["--gt", str(tmp_path), "--pred", "p.parquet", "--by-leakage", "--leak-distance", bad]
    assert main(argv) == 2
    assert "--leak-distance must be finite metres > 0" in capsys.readouterr().err


def test_the_cli_default_leak_distance_is_the_library_s() -> None:
    from mapdata.cli.evaluate_map import DEFAULT_LEAK_DISTANCE_M as cli_default
    from mapdata.eval.leakage import DEFAULT_LEAK_DISTANCE_M

    assert cli_default == DEFAULT_LEAK_DISTANCE_M
