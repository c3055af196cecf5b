"""tables.split_scene_names reads the devkit's split lists with `ast`: the same scene names
as `create_splits_scenes()`, without importing the devkit; a file it cannot read is named."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mapdata.converters.nuscenes import tables, tracks
from mapdata.converters.nuscenes.tables import SPLITS, official_split_lists, split_scene_names
from mapdata.errors import InputError

_VERSIONS = {
    "train": "v1.0-trainval",
    "val": "v1.0-trainval",
    "test": "v1.0-test",
    "mini_train": "v1.0-mini",
    "mini_val": "v1.0-mini",
}


@pytest.mark.parametrize("split", SPLITS)
def test_equal_to_the_devkit(split: str) -> None:
    from nuscenes.utils.splits import create_splits_scenes

    assert split_scene_names(split, _VERSIONS[split]) == list(create_splits_scenes()[split])


@pytest.mark.parametrize("version", ["v1.0-trainval", "v1.0-mini", "v1.0-test"])
def test_tracks_official_splits_equal_to_the_devkit(version: str) -> None:
    """The split lists `list_tasks` hands to the split assignment (tracks.official_splits)."""
    from nuscenes.utils.splits import create_splits_scenes

    devkit = create_splits_scenes()
    splits = tracks.official_splits(version)
    assert splits and splits == {name: tuple(devkit[name]) for name in splits}


def test_the_file_is_the_devkit_module() -> None:
    import nuscenes.utils.splits

    assert tables.devkit_splits_file() == Path(nuscenes.utils.splits.__file__)


def test_the_devkit_is_not_imported() -> None:
    code = (
        "import sys\n"
        "from mapdata.converters.nuscenes.tables import split_scene_names\n"
        "from mapdata.converters.nuscenes.tracks import official_splits\n"
        "assert len(split_scene_names('val', 'v1.0-trainval')) == 150\n"
        "assert len(official_splits('v1.0-trainval')['train']) == 700\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('nuscenes', 'matplotlib')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert done.stdout.strip() == "[]"


def _splits_text(**replace: str) -> str:
    lines = {
        "train_detect": "train_detect = ['scene-0001', 'scene-0003']",
        "train_track": "train_track = \\\n    ['scene-0002', 'scene-0001']",
        "train": "train = list(sorted(set(train_detect + train_track)))",
        "val": "val = ['scene-0004']",
        "test": "test = []",
        "mini_train": "mini_train = ['scene-0061']",
        "mini_val": "mini_val = ['scene-0103']",
    }
    lines.update(replace)
    return "from nuscenes import NuScenes\n\n" + "\n".join(lines.values()) + "\n"


def test_a_splits_file_is_read_not_run(tmp_path: Path) -> None:
    path = tmp_path / "splits.py"
    path.write_text(_splits_text(test="raise SystemExit(3)\ntest = ['scene-0005']"))
    splits = official_split_lists(path)
    assert splits["train"] == ["scene-0001", "scene-0002", "scene-0003"]
    assert splits["test"] == ["scene-0005"]
    assert splits["mini_val"] == ["scene-0103"]


@pytest.mark.parametrize(
    ("replace", "problem"),
    [
        ({"val": "val = ['scene-0004'"}, "cannot read the nuScenes split lists"),
        ({"train": "train = train_detect"}, "[train]: expected train = list(sorted(set("),
        ({"mini_val": "mini_val = ['scene-0103', 7]"}, "no list literal of scene names for"),
        ({"val": "validation = []"}, "for ['val']"),
    ],
)
def test_unreadable_splits_file_is_named(
    tmp_path: Path, replace: dict[str, str], problem: str
) -> None:
    path = tmp_path / "splits.py"
    path.write_text(_splits_text(**replace))
    with pytest.raises(InputError, match=r"splits\.py") as raised:
        official_split_lists(path)
    assert problem in str(raised.value)


def test_missing_splits_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.py: cannot read"):
        official_split_lists(tmp_path / "nope.py")
