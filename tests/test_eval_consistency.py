"""C-mAP (evaluate(..., consistency=...)) against a transcription of MapTracker's script."""

from __future__ import annotations

import numpy as np
import pytest

from mapdata.eval import evaluate
from mapdata.eval.consistency import Tracks, cmap_thresholds
from mapdata.eval.protocol import load_protocol
from mapdata.types import CLASS_NAMES
from tests.reference import maptracker_cmap as reference

ROI = (-30.0, -15.0, 30.0, 15.0)
SCORING = load_protocol("streammapnet").scoring(ROI)  # 200 points per line, as MapTracker's
# Our class id -> MapTracker's label (its cat2id: ped_crossing 0, divider 1, boundary 2).
LABEL = {0: 1, 1: 0, 2: 2}


def scenario(seed: int, switch: float, false_positives: int = 3, frames: int = 6) -> dict:
    """Scenes of straight GT lines with stable ids, every class in every frame (MapTracker
    drops the predictions of a class a frame has no GT of), and noisy predictions whose track
    id switches with probability `switch` per frame; distinct scores; sample ids that do not
    sort in time order. Up to `false_positives` - 1 random lines per frame, each its own
    track."""
    rng = np.random.default_rng(seed)
    gt, gt_ids, pred, pred_ids, scene_of = {}, {}, {}, {}, {}
    order: dict[str, list[str]] = {}
    next_track = 1000
    for s in range(3):
        scene = f"scene-{s}"
        elements = [(c, e) for c in range(3) for e in range(int(rng.integers(1, 4)))]
        lines = {key: rng.uniform((-25, -12), (25, 12), (2, 2)) for key in elements}
        tracks = {key: 100 * s + i for i, key in enumerate(elements)}
        pred_track = {key: key[0] * 10_000 + next_track + i for i, key in enumerate(elements)}
        next_track += len(elements)
        order[scene] = []
        for f in range(frames):
            sid = f"{rng.integers(16**8):08x}"
            order[scene].append(sid)
            scene_of[sid] = (scene, 1_000_000 * f)
            gt[sid] = (
                np.array([c for c, _ in elements], np.int64),
                [lines[key] + 0.2 * f for key in elements],
            )
            gt_ids[sid] = np.array([tracks[key] for key in elements], np.int64)
            classes, polylines, ids = [], [], []
            for key in elements:
                if rng.random() < switch:
                    next_track += 1
                    pred_track[key] = key[0] * 10_000 + next_track
                if rng.random() < 0.85:
                    start, end = lines[key] + 0.2 * f
                    t = np.linspace(0, 1, 5)[:, None]
                    noise = rng.normal(0, rng.choice([0.1, 0.4, 0.9, 1.6]), (5, 2))
                    classes.append(key[0])
                    polylines.append(start + t * (end - start) + noise)
                    ids.append(pred_track[key])
            for _ in range(int(rng.integers(0, false_positives))):
                classes.append(int(rng.integers(0, 3)))
                polylines.append(rng.uniform((-25, -12), (25, 12), (3, 2)))
                next_track += 1
                ids.append(next_track)
            pred[sid] = (np.array(classes, np.int64), rng.uniform(0, 1, len(classes)), polylines)
            pred_ids[sid] = np.array(ids, np.int64)
    return {
        "gt": gt,
        "gt_ids": gt_ids,
        "pred": pred,
        "pred_ids": pred_ids,
        "scene_of": scene_of,
        "order": order,
    }


def maptracker_inputs(case: dict) -> tuple[dict, dict, dict, dict]:
    """The same case in MapTracker's structures."""
    raw_gts, raw_preds, gt_matching = {}, {}, {}
    for scene, tokens in case["order"].items():
        instance_ids = []
        for local_idx, sid in enumerate(tokens):
            classes, lines = case["gt"][sid]
            per_label: dict[int, list] = {label: [] for label in range(3)}
            ids: dict[int, dict[int, int]] = {label: {} for label in range(3)}
            for c, line, track in zip(classes, lines, case["gt_ids"][sid], strict=True):
                label = LABEL[int(c)]
                ids[label][len(per_label[label])] = int(track)
                per_label[label].append(line)
            raw_gts[sid] = per_label
            instance_ids.append(ids)
            classes, scores, polylines = case["pred"][sid]
            raw_preds[sid] = {
                "labels": [LABEL[int(c)] for c in classes],
                "scores": list(scores),
                "vectors": polylines,
                "global_ids": [int(i) for i in case["pred_ids"][sid]],
                "scene_name": scene,
                "local_idx": local_idx,
            }
        gt_matching[scene] = {"instance_ids": instance_ids}
    return raw_gts, raw_preds, gt_matching, case["order"]


def ours(case: dict):
    tracks = Tracks(case["gt_ids"], case["pred_ids"], case["scene_of"], cmap_thresholds(ROI))
    return evaluate(case["gt"], case["pred"], (0.5, 1.0, 1.5), scoring=SCORING, consistency=tracks)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_c_map_equals_maptracker_script(seed: int) -> None:
    case = scenario(seed, switch=0.25)
    inputs = maptracker_inputs(case)
    theirs, their_cmap = reference.cmap(*inputs, roi_size=(60, 30), consist=True)
    plain, their_map = reference.cmap(*inputs, roi_size=(60, 30), consist=False)
    result = ours(case)
    assert result.consistency is not None
    for name in CLASS_NAMES:
        for t in (0.5, 1.0, 1.5):
            assert abs(result.consistency.ap[name][t] - theirs[t][name][f"AP@{t}"]) < 1e-9
            assert abs(result.ap[name][t] - plain[t][name][f"AP@{t}"]) < 1e-9
    assert abs(result.consistency.c_map - their_cmap) < 1e-9
    assert abs(result.consistency.plain_map - their_map) < 1e-9
    assert result.consistency.c_map < result.consistency.plain_map  # switches were punished


def test_no_switches_no_penalty() -> None:
    result = ours(scenario(5, switch=0.0, false_positives=1))
    assert result.consistency is not None
    assert result.consistency.c_map == result.consistency.plain_map
    document = result.to_json_dict()
    assert document["C-mAP"] == result.consistency.c_map
    assert document["consistency"]["thresholds"] == [0.5, 1.0, 1.5]
    assert set(document["consistency"]["ap"]) == set(CLASS_NAMES)


def test_switch_makes_a_true_positive_false() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    gt = {f"f{i}": (np.array([0]), [line]) for i in range(3)}
    pred = {f"f{i}": (np.array([0]), np.array([0.9 - 0.1 * i]), [line]) for i in range(3)}
    tracks = Tracks(
        gt={sid: np.array([7]) for sid in gt},
        pred={"f0": np.array([1]), "f1": np.array([2]), "f2": np.array([1])},
        scene={"f0": ("s", 0), "f1": ("s", 1), "f2": ("s", 2)},
        thresholds=(0.5, 1.0, 1.5),
    )
    result = evaluate(gt, pred, (0.5,), scoring=SCORING, consistency=tracks)
    assert result.ap["divider"][0.5] == 1.0
    # Frame f1's match is a false positive (track 2 on track 1's element): recall 1/3 at
    # precision 1, then 2/3 at precision 2/3 of the 3 GT.
    assert result.consistency is not None
    assert result.consistency.ap["divider"][0.5] == pytest.approx(1 / 3 + 1 / 3 * 2 / 3)


def test_thresholds_follow_the_roi() -> None:
    assert cmap_thresholds((-50.0, -25.0, 50.0, 25.0)) == (1.0, 1.5, 2.0)
    with pytest.raises(ValueError, match="60 m or 100 m"):
        cmap_thresholds((-40.0, -15.0, 40.0, 15.0))


def test_misaligned_track_ids_are_refused() -> None:
    case = scenario(1, switch=0.1)
    first = next(sid for sid, ids in case["pred_ids"].items() if len(ids))
    short = {**case["pred_ids"], first: case["pred_ids"][first][:-1]}
    tracks = Tracks(case["gt_ids"], short, case["scene_of"], (0.5, 1.0, 1.5))
    with pytest.raises(ValueError, match=f"sample {first}: .* track ids for"):
        evaluate(case["gt"], case["pred"], (0.5,), scoring=SCORING, consistency=tracks)
