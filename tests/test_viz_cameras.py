"""`mapdata show --cameras`: the GT and predictions drawn into every camera, lines cut at the
near plane, the cameras arranged beside the top-down view, blank canvases where no image
exists (the real AV2 fixture's calibration), and the command's exit codes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.cache.reader import MapCache
from mapdata.cli import prepare_av2, show
from mapdata.eval import write_predictions
from mapdata.types import MapClass
from mapdata.viz.camera_views import CameraView, sample_views
from mapdata.viz.cameras import arrange, draw_view, image_runs
from mapdata.viz.palette import GT_COLOURS, PRED_COLOURS
from tests.camera_caches import CameraCaches, write_camera_caches

# A camera 1 m above the GT frame's origin looking forward (x), 500 px focal, 400 x 300 px.
K = np.array([[500.0, 0, 199.5], [0, 500.0, 149.5], [0, 0, 1]])
CAM_FROM_GT = np.array([[0.0, -1, 0, 0], [0, 0, -1, 1.0], [1, 0, 0, 0], [0, 0, 0, 1]])
EGO2IMG = np.block([[K, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]) @ CAM_FROM_GT


@pytest.fixture(scope="module")
def caches(tmp_path_factory: pytest.TempPathFactory) -> CameraCaches:
    return write_camera_caches(tmp_path_factory.mktemp("viz-cams"))


def _rgb(path: Path) -> np.ndarray:
    return cv2.imread(str(path))[..., ::-1]


def _has(image: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int(np.all(image == np.array(colour, np.uint8), axis=-1).sum())


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.floats(-40, 40), st.floats(-20, 20)), min_size=2, max_size=8))
def test_runs_are_cut_exactly_at_the_near_plane(xy) -> None:
    points = np.c_[np.array(xy), np.zeros(len(xy))]
    near = 0.5
    for run in image_runs(points, EGO2IMG, near):
        # Back from pixels to the ground plane z = 0: depth = x for this camera.
        v = run[:, 1]
        with np.errstate(divide="ignore"):
            depth = 500.0 * 1.0 / (v - 149.5)
        assert np.all(depth >= near - 1e-6)
    in_front = points[:, 0] >= near
    runs = image_runs(points, EGO2IMG, near)
    if in_front.all():
        assert len(runs) == 1 and len(runs[0]) == len(points)
    if not in_front.any():
        assert runs == []


def test_a_segment_crossing_the_plane_ends_on_it() -> None:
    run = image_runs(np.array([[-5.0, 0, 0], [5.0, 0, 0]]), EGO2IMG, 0.5)
    assert len(run) == 1
    # Ground point (0.5, 0, 0): 1 m below the camera at 0.5 m depth -> v = 149.5 + 1000.
    np.testing.assert_allclose(run[0][0], [199.5, 1149.5])
    np.testing.assert_allclose(run[0][1], [199.5, 149.5 + 100.0])


def test_lines_are_drawn_where_they_project(caches: CameraCaches) -> None:
    sample = MapCache(caches.nus_cache)[0]
    blank = CameraView("CAM_TEST", None, (400, 300), EGO2IMG)
    tile = draw_view(blank, sample, -1.0, None)
    near = {}  # class id -> pixels within 3 px of that class's projected lines
    for class_id, line in zip(sample.instance_class, sample.instance_polyline, strict=True):
        points = np.c_[np.asarray(line)[:, :2], np.full(len(line), -1.0)]
        mask = near.setdefault(int(class_id), np.zeros(tile.shape[:2], np.uint8))
        for run in image_runs(points, EGO2IMG):
            cv2.polylines(mask, [np.round(np.clip(run, -1e5, 1e5)).astype(np.int32)], False, 1, 7)
    drawn = 0
    for class_id, mask in near.items():
        lit = np.all(tile == np.array(GT_COLOURS[MapClass(class_id)], np.uint8), axis=-1)
        assert not (lit & (mask == 0)).any()  # every pixel of the colour lies on a line
        drawn += int(lit.sum())
    assert drawn > 100


def test_show_cameras_draws_gt_and_predictions_on_every_camera(
    caches: CameraCaches, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sample = MapCache(caches.nus_cache)[0]
    shifted = [np.asarray(p)[:, :2] + [0.0, 0.5] for p in sample.instance_polyline]
    pred = tmp_path / "pred.parquet"
    classes = np.asarray(sample.instance_class, np.int64)
    write_predictions(pred, {sample.sample_id: (classes, np.full(len(classes), 0.9), shifted)})
    out = tmp_path / "cams.png"
    argv = [str(caches.nus_cache), "--index", "0", "--cameras", "--pred", str(pred)]
    assert show.main([*argv, "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    picture = _rgb(out)
    plain = tmp_path / "bev.png"
    assert show.main([str(caches.nus_cache), "--index", "0", "--out", str(plain)]) == 0
    bev_width = _rgb(plain).shape[1]
    assert picture.shape[1] > 2 * bev_width  # the cameras beside the top-down view
    cameras = picture[:, : picture.shape[1] - bev_width // 2 - 40]
    views = sample_views(sample, "nuscenes", "lidar", caches.nus_root, caches.nus_cache)
    assert [v.image is not None for v in views.views] == [True] * 6
    for class_id in set(classes.tolist()):
        assert _has(cameras, GT_COLOURS[MapClass(class_id)]) > 20
        assert _has(cameras, PRED_COLOURS[MapClass(class_id)]) > 20


def test_arrangement_puts_the_front_row_on_top() -> None:
    rows = arrange("nuscenes", ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK",
                                "CAM_BACK_LEFT", "CAM_BACK_RIGHT"])  # fmt: skip
    assert rows[0] == ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT")
    assert rows[1] == ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT")
    assert arrange("elsewhere", ["a", "b"]) == (("a", "b"),)


def test_missing_images_are_blank_canvases_counted(
    caches: CameraCaches, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "nus"
    shutil.copytree(caches.nus_root, root)
    sample = MapCache(caches.nus_cache)[0]
    (root / sample.cameras[0].path).unlink()
    out = tmp_path / "cams.png"
    argv = [str(caches.nus_cache), "--cameras", "--root", str(root), "--out", str(out)]
    assert show.main(argv) == 0
    assert "1 of 6 camera images not found" in capsys.readouterr().err
    assert out.is_file()


def test_real_fixture_calibration_over_blank_canvases(
    av2_sensor_val: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An AV2 `--frames poses` cache of log 7fab2350 (real poses and calibration, no images):
    the map drawn through the log's seven real ring cameras on blank canvases."""
    log = "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
    split = tmp_path / "data" / "val"
    split.mkdir(parents=True)
    (split / log).symlink_to(av2_sensor_val / log)
    cache = tmp_path / "cache"
    argv = ["--root", str(split.parent), "--split", "val", "--frames", "poses", "--hz", "1"]
    assert prepare_av2.main([*argv, "--out", str(cache), "--workers", "1"]) == 0
    out = tmp_path / "cams.png"
    capsys.readouterr()
    assert show.main([str(cache), "--index", "3", "--cameras", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "no camera records" in err and "7 of 7 camera images not found" in err
    picture = _rgb(out)
    assert _has(picture[:, :1500], GT_COLOURS[MapClass.BOUNDARY]) > 50
    assert json.loads((cache / "manifest.json").read_text())["dataset_root"] == str(
        split.parent.resolve()
    )


def test_bad_arguments_exit_2(caches: CameraCaches, tmp_path: Path) -> None:
    assert show.main([str(caches.nus_cache), "--root", str(tmp_path)]) == 2  # needs --cameras
    missing = tmp_path / "nowhere"
    assert show.main([str(caches.nus_cache), "--cameras", "--root", str(missing)]) == 2
    assert show.main([str(tmp_path), "--cameras"]) == 2  # not a cache
