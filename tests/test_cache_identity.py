"""A cache's identity (issue 14, item 2): source options recorded and checked on resume;
`ordering` is a read-time option, not part of it; caches written before stay usable."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapdata.cache.reader import MapCache
from mapdata.cache.synthetic import synthetic_samples
from mapdata.cache.torch import MapDataset, collate_samples
from mapdata.cache.writer import CacheWriter
from mapdata.errors import InputError
from mapdata.types import GTConfig, MapSample

AV2_OPTIONS = {"frames": "annotated", "hz": 10.0, "include_failed_logs": False}
# GTConfig().config_hash on main at 92a0b28, when the config still held `ordering`.
MAIN_HASHES = {
    "maptr_v2": "d121f9428c7fab947f67d2e0a2912b7e145c116e5af9faf6ca72deae44cc9ab2",
    "full": "701ea2b32e77ef55ad25e7f0d53b6940ba63a91da47fa044ec428ea31be181fb",
}


@pytest.fixture
def samples() -> list[MapSample]:
    return synthetic_samples(8, GTConfig(), samples_per_scene=4, counts=(1, 1, 1))


def _write(out: Path, samples: list[MapSample], **kwargs: object) -> CacheWriter:
    with CacheWriter(out, GTConfig(), "synthetic", "val", shard_size=3, **kwargs) as writer:  # type: ignore[arg-type]
        for sample in samples:
            writer.add(sample)
    return writer


def test_source_options_are_recorded_and_a_change_is_refused_naming_it(
    tmp_path: Path, samples: list[MapSample]
) -> None:
    out = tmp_path / "c"
    _write(out, samples[:5], source_options=AV2_OPTIONS)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["source_options"] == AV2_OPTIONS
    # The same options resume.
    writer = _write(out, samples, source_options=dict(AV2_OPTIONS))
    assert (writer.close().skipped, writer.close().written) == (5, 3)
    # 10 Hz then 3 Hz would mix frame sets: refused, naming the option, old -> new.
    with pytest.raises(InputError, match=r"manifest\.json.*--hz: 10\.0 -> 3\.0.*--overwrite"):
        CacheWriter(out, GTConfig(), "synthetic", "val", source_options={**AV2_OPTIONS, "hz": 3.0})
    with pytest.raises(InputError, match=r"--frames: 'annotated' -> 'all'"):
        CacheWriter(
            out, GTConfig(), "synthetic", "val", source_options={**AV2_OPTIONS, "frames": "all"}
        )
    with pytest.raises(InputError, match=r"--include-failed-logs: False -> True"):
        CacheWriter(
            out,
            GTConfig(),
            "synthetic",
            "val",
            source_options={**AV2_OPTIONS, "include_failed_logs": True},
        )
    with pytest.raises(InputError, match=r"--hz: 10\.0 -> not given"):
        CacheWriter(out, GTConfig(), "synthetic", "val")
    # --overwrite replaces the cache and records the new options.
    _write(out, samples[:2], source_options={**AV2_OPTIONS, "hz": 3.0}, overwrite=True)
    assert MapCache(out).manifest["source_options"]["hz"] == 3.0
    assert len(MapCache(out)) == 2


def test_bad_source_option_values_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="hz"):
        CacheWriter(
            tmp_path / "c", GTConfig(), "synthetic", "val", source_options={"hz": float("inf")}
        )
    with pytest.raises(ValueError, match="roi"):
        CacheWriter(tmp_path / "c", GTConfig(), "synthetic", "val", source_options={"roi": [1, 2]})  # type: ignore[dict-item]


def _as_written_by_main(out: Path, ordering: str) -> None:
    """Rewrite a manifest as main at 92a0b28 wrote it: `ordering` in the config and in its
    hash, `num_orderings`, no `source_options`."""
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["config"]["ordering"] = ordering
    manifest["config_hash"] = MAIN_HASHES[ordering]
    manifest["num_orderings"] = 19 if ordering == "maptr_v2" else 38
    manifest.pop("source_options", None)
    path.write_text(json.dumps(manifest, indent=1) + "\n")


@pytest.mark.parametrize("ordering", ["maptr_v2", "full"])
def test_caches_written_by_main_stay_readable_and_resumable(
    tmp_path: Path, samples: list[MapSample], ordering: str
) -> None:
    """A cache made with `--ordering full` on main resumes under today's default config."""
    out = tmp_path / "c"
    _write(out, samples[:5])
    _as_written_by_main(out, ordering)
    cache = MapCache(out)
    assert cache.config == GTConfig() and len(cache) == 5
    writer = _write(out, samples, source_options=AV2_OPTIONS)
    summary = writer.close()
    assert (summary.skipped, summary.written) == (5, 3)
    manifest = json.loads((out / "manifest.json").read_text())
    assert "ordering" not in manifest["config"]
    assert manifest["config_hash"] == GTConfig().config_hash
    assert manifest["source_options"] == AV2_OPTIONS  # recorded by the first resume
    assert sorted(MapCache(out).sample_ids) == sorted(s.sample_id for s in samples)


def test_an_edited_legacy_manifest_is_still_caught(
    tmp_path: Path, samples: list[MapSample]
) -> None:
    out = tmp_path / "c"
    _write(out, samples[:2])
    _as_written_by_main(out, "full")
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["config"]["thickness"] = 5
    path.write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="config_hash does not match"):
        MapCache(out)


def test_ordering_is_chosen_at_read_time(tmp_path: Path, samples: list[MapSample]) -> None:
    out = tmp_path / "c"
    _write(out, samples)
    default = MapDataset(out)
    full = MapDataset(out, ordering="full")
    indices = list(range(len(default)))
    assert default.collate(default.__getitems__(indices))["orderings"].shape[2] == 19
    assert full.collate(full.__getitems__(indices))["orderings"].shape[2] == 38
    assert collate_samples(samples, GTConfig())["orderings"].shape[2] == 19
    with pytest.raises(ValueError, match="ordering"):
        MapDataset(out, ordering="v4")
