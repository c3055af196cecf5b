"""export_maptr's --out, --root and --can-bus, checked before the pickle is built: exit 2 naming
what is wrong (real subprocesses: the exit code is the point); a missing CAN bus is a warning."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from maptr_caches import write_av2_cache, write_nuscenes_cache

from mapdata.cli.export_maptr import main as export_main
from mapdata.synthetic.nuscenes import write_nuscenes

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("export-args")
    write_nuscenes_cache(base)
    write_av2_cache(base)
    return base


def _export(cache: Path, root: Path | str, out: Path | str, *extra: str) -> tuple[int, str]:
    argv = ["--cache", str(cache), "--root", str(root), "--out", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-m", "mapdata.cli.export_maptr", *argv, *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert "Traceback" not in done.stderr
    return done.returncode, done.stderr


def _read_only_folder(tmp_path: Path) -> Path:
    """A folder this process cannot write in (root ignores modes: /sys refuses even root)."""
    if os.geteuid() == 0:
        return Path("/sys")
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    return folder


def test_out_that_cannot_be_written_exits_2_before_the_work(base: Path, tmp_path: Path) -> None:
    cache, root = base / "nus-cache", base / "nuscenes"
    cases = {
        "is a directory": tmp_path,
        "does not exist": tmp_path / "missing-folder" / "out.pkl",
        "cannot write in": _read_only_folder(tmp_path) / "out.pkl",
    }
    for problem, out in cases.items():
        code, err = _export(cache, root, out)
        assert code == 2 and problem in err and str(out) in err, (problem, err)
        assert not Path(out).is_file()


def test_root_that_does_not_exist_exits_2(base: Path, tmp_path: Path) -> None:
    for cache in (base / "nus-cache", base / "av2-cache"):
        code, err = _export(cache, tmp_path / "nowhere", tmp_path / "out.pkl")
        assert code == 2 and "--root does not exist" in err and "nowhere" in err
        assert not (tmp_path / "out.pkl").exists()


def test_root_of_another_dataset_exits_2(base: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.pkl"
    code, err = _export(base / "nus-cache", base / "av2", out)  # AV2 root, nuScenes cache
    assert code == 2 and "no nuScenes version folder 'v1.0-mini'" in err
    code, err = _export(base / "av2-cache", base / "nuscenes", out)  # and the other way
    assert code == 2 and "lidar and camera files of the cache are missing" in err
    other = tmp_path / "other-nuscenes"  # same layout, another dataset's tokens
    write_nuscenes(other, num_scenes=2, samples_per_scene=4, seed=6, mask_resolution=None)
    code, err = _export(base / "nus-cache", other, out)
    assert code == 2 and "not in this dataset" in err and "sample.json" in err
    assert not out.exists()


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_root_that_lost_a_file_exits_2_naming_it(base: Path, tmp_path: Path, dataset: str) -> None:
    root = tmp_path / dataset
    shutil.copytree(base / dataset, root)
    camera = "CAM_BACK" if dataset == "nuscenes" else "ring_rear_left"
    lost = sorted(p for p in root.rglob("*") if p.is_file() and camera in str(p))[0]
    lost.unlink()
    cache = base / ("nus-cache" if dataset == "nuscenes" else "av2-cache")
    code, err = _export(cache, root, tmp_path / "out.pkl")
    assert code == 2 and "1 of" in err and str(lost.relative_to(root)) in err
    assert not (tmp_path / "out.pkl").exists()


def _export_here(cache: Path, root: Path, out: Path, *extra: str) -> int:
    """In this process (the exit codes above are checked in real subprocesses)."""
    return export_main(["--cache", str(cache), "--root", str(root), "--out", str(out), *extra])


def test_missing_can_bus_is_zeros_with_a_warning_counting_the_samples(
    base: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "nuscenes"
    shutil.copytree(base / "nuscenes", root)
    cache = base / "nus-cache"
    files = sorted((root / "can_bus").glob("*_pose.json"))
    assert len(files) == 2  # two scenes; the cache holds one (mini_train)
    assert _export_here(cache, root, tmp_path / "a.pkl", "--no-progress") == 0
    with open(tmp_path / "a.pkl", "rb") as f:
        infos = pickle.load(f)["infos"]
    assert all(info["can_bus"].any() for info in infos)
    capsys.readouterr()
    names = {f.name.removesuffix("_pose.json") for f in files}
    scene = next(iter(names & {_scene_name(root, info["scene_token"]) for info in infos}))
    (root / "can_bus" / f"{(names - {scene}).pop()}_pose.json").unlink()  # not the cache's
    assert _export_here(cache, root, tmp_path / "b.pkl", "--no-progress") == 0
    assert "warning" not in capsys.readouterr().err
    (root / "can_bus" / f"{scene}_pose.json").unlink()
    assert _export_here(cache, root, tmp_path / "b.pkl", "--no-progress") == 0
    err = capsys.readouterr().err
    assert "can_bus is 18 zeros for 4 of 4 samples: no CAN bus pose data in" in err
    assert f"for 1 scene(s) ({scene})" in err
    with open(tmp_path / "b.pkl", "rb") as f:
        assert not any(info["can_bus"].any() for info in pickle.load(f)["infos"])
    shutil.rmtree(root / "can_bus")
    assert _export_here(cache, root, tmp_path / "c.pkl", "--no-progress") == 0
    assert "can_bus is 18 zeros for 4 of 4 samples: no CAN bus expansion" in capsys.readouterr().err


def _scene_name(root: Path, token: str) -> str:
    scenes = json.loads((root / "v1.0-mini" / "scene.json").read_text())
    return next(s["name"] for s in scenes if s["token"] == token)


def test_can_bus_folder_given_and_missing_exits_2(
    base: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cache, root, out = base / "nus-cache", base / "nuscenes", tmp_path / "out.pkl"
    assert _export_here(cache, root, out, "--can-bus", str(tmp_path / "can_bus")) == 2
    assert "--can-bus is not a directory" in capsys.readouterr().err
    assert not out.exists()
    assert _export_here(cache, root, out, "--can-bus", str(root / "can_bus")) == 0
    av2 = _export_here(base / "av2-cache", base / "av2", out, "--can-bus", str(tmp_path))
    assert av2 == 2 and "--can-bus is for nuScenes caches" in capsys.readouterr().err
