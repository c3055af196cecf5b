"""Split sets: the shipped lists against their sources' counts, the geo split's guarantee
(no sample of one split within the linking distance of another's) and the leakage figures."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.splits import GeoSplitOptions, Track, geo_split, linked_groups, published_splits
from mapdata.splits.assign import assign_splits, training_split_of
from mapdata.splits.leakage import split_leakage
from mapdata.splits.options import parse_ratios

ROI = (-30.0, -15.0, 30.0, 15.0)

# (dataset, split set) -> split -> count, as their sources give them (StreamMapNet:
# nusc_split.py TRAIN_SCENES / VAL_SCENES and av2_{train,val}_split.txt; Lilja et al.: the
# near-extrapolation txt files and the far-extrapolation city files).
SOURCE_COUNTS = {
    ("nuscenes", "streammapnet"): {"train": 698, "val": 148},
    ("av2", "streammapnet"): {"train": 749, "val": 149},
    ("nuscenes", "lilja-near"): {"train": 657, "val": 124, "test": 137},
    ("av2", "lilja-near"): {"train": 696, "val": 151, "test": 151},
    ("nuscenes", "lilja-far"): {"train_a": 753, "val_a": 247, "train_b": 797, "val_b": 203},
    ("av2", "lilja-far"): {
        "train_a": 704,
        "val_a": 294,
        "train_b": 648,
        "val_b": 350,
        "train_c": 644,
        "val_c": 354,
    },
}


@pytest.mark.parametrize(("dataset", "split_set"), sorted(SOURCE_COUNTS))
def test_shipped_lists_match_their_sources(dataset: str, split_set: str) -> None:
    lists = published_splits(dataset, split_set)
    assert {name: len(names) for name, names in lists.splits.items()} == SOURCE_COUNTS[
        (dataset, split_set)
    ]
    assert re.fullmatch(r"[0-9a-f]{40}", lists.source["commit"])
    assert lists.source["repository"] and lists.source["paths"]
    for names in lists.splits.values():
        assert len(set(names)) == len(names)
    folds = {name.rpartition("_")[2] if "_" in name else "" for name in lists.splits}
    for fold in folds:  # within a fold, training and evaluation scenes never meet
        members = [n for n in lists.splits if (n.rpartition("_")[2] if "_" in n else "") == fold]
        for a, b in itertools.combinations(members, 2):
            assert not set(lists.splits[a]) & set(lists.splits[b]), (a, b)


def test_streammapnet_lists_leave_out_what_their_sources_leave_out() -> None:
    nus = published_splits("nuscenes", "streammapnet")
    from nuscenes.utils import splits

    official = set(splits.train) | set(splits.val)
    listed = set(nus.names("train")) | set(nus.names("val"))
    assert listed <= official
    assert sorted(official - listed) == ["scene-0410", "scene-0641", "scene-0805", "scene-0910"]
    av2 = published_splits("av2", "streammapnet")
    assert len(av2.excluded) == 6  # FAIL_LOGS of its converter
    # Three of them are in its train list; the converter drops them, and so do we.
    assert len(set(av2.excluded) & set(av2.names("train"))) == 3
    assignment = assign_splits("streammapnet", "av2", av2.names("train"), {})
    assert len(assignment.names("train")) == 746
    assert assignment.excluded == tuple(sorted(set(av2.excluded) & set(av2.names("train"))))


def test_an_unknown_split_names_the_split_sets_splits() -> None:
    with pytest.raises(ValueError, match="train_a, val_a"):
        published_splits("nuscenes", "lilja-far").names("val")


def test_training_split_of() -> None:
    assert training_split_of("val") == "train"
    assert training_split_of("test") == "train"
    assert training_split_of("val_b") == "train_b"
    assert training_split_of("mini_val") == "mini_train"


def test_parse_ratios_keeps_order_and_refuses_garbage() -> None:
    assert parse_ratios("train=0.7,val=0.2,test=0.1") == {"train": 0.7, "val": 0.2, "test": 0.1}
    with pytest.raises(Exception, match=r"want train=0\.8"):
        parse_ratios("train:0.8")
    with pytest.raises(ValueError, match="sum to 1"):
        GeoSplitOptions(ratios={"train": 0.8, "val": 0.1})


@st.composite
def city_tracks(draw: st.DrawFn) -> list[Track]:
    """Up to 12 short random drives over two cities, a few hundred metres across."""
    count = draw(st.integers(1, 12))
    tracks = []
    for i in range(count):
        start = np.array(draw(st.tuples(st.floats(0, 400), st.floats(0, 400))))
        heading = draw(st.floats(-math.pi, math.pi))
        steps = draw(st.integers(1, 15))
        spacing = draw(st.floats(0.5, 8.0))
        along = np.arange(steps) * spacing
        xy = start + along[:, None] * np.array([math.cos(heading), math.sin(heading)])
        city = draw(st.sampled_from(["A", "B"]))
        tracks.append(Track(f"scene-{i:02d}", city, xy, np.full(steps, heading)))
    return tracks


def _min_distance(a: Track, b: Track) -> float:
    return float(np.min(np.linalg.norm(a.xy[:, None] - b.xy[None], axis=2)))


@settings(max_examples=150, deadline=None)
@given(city_tracks(), st.floats(5.0, 120.0))
def test_property_linked_groups_are_the_brute_force_components(
    tracks: list[Track], distance: float
) -> None:
    groups = linked_groups(tracks, distance)
    group_of = {i: g for g, members in enumerate(groups) for i in members}
    assert sorted(group_of) == list(range(len(tracks)))
    for i, j in itertools.combinations(range(len(tracks)), 2):
        close = tracks[i].city == tracks[j].city and _min_distance(tracks[i], tracks[j]) <= distance
        if close:  # linked directly -> same group
            assert group_of[i] == group_of[j]
    for members in groups:  # each group is connected through links
        reached = {members[0]}
        frontier = [members[0]]
        while frontier:
            i = frontier.pop()
            for j in members:
                same_city = tracks[i].city == tracks[j].city
                if (
                    j not in reached
                    and same_city
                    and _min_distance(tracks[i], tracks[j]) <= distance
                ):
                    reached.add(j)
                    frontier.append(j)
        assert reached == set(members)


@settings(max_examples=150, deadline=None)
@given(city_tracks(), st.integers(0, 3))
def test_property_geo_split_keeps_splits_apart(tracks: list[Track], seed: int) -> None:
    options = GeoSplitOptions(ratios={"train": 0.7, "val": 0.3}, distance=67.0, seed=seed)
    split = geo_split(tracks, options)
    assert geo_split(tracks, options) == split  # deterministic
    assigned = [name for names in split.values() for name in names]
    assert sorted(assigned) == sorted(t.scene for t in tracks)  # each scene exactly once
    by_name = {t.scene: t for t in tracks}
    for a in split["train"]:
        for b in split["val"]:
            ta, tb = by_name[a], by_name[b]
            if ta.city == tb.city:
                assert _min_distance(ta, tb) > options.distance


def test_geo_split_reaches_the_ratio_with_many_small_groups() -> None:
    tracks = [
        Track(f"s{i:03d}", "A", np.array([[i * 1000.0, 0.0], [i * 1000.0 + 5, 0]]), np.zeros(2))
        for i in range(100)
    ]
    split = geo_split(tracks, GeoSplitOptions(ratios={"train": 0.8, "val": 0.2}))
    assert (len(split["train"]), len(split["val"])) == (80, 20)
    other = geo_split(tracks, GeoSplitOptions(ratios={"train": 0.8, "val": 0.2}, seed=1))
    assert len(other["val"]) == 20 and other != split  # the seed draws other groups


def test_leakage_figures_on_a_hand_made_case() -> None:
    train = [Track("t", "A", np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros(2))]
    val = [
        # 3 m to the side of a training sample: within 5 m and inside its ROI
        Track("v1", "A", np.array([[0.0, 3.0]]), np.zeros(1)),
        # 25 m ahead of the last training sample: inside its ROI (x <= 30), not within 5 m
        Track("v2", "A", np.array([[35.0, 0.0]]), np.zeros(1)),
        # 20 m to the side: outside every ROI (|y| > 15)
        Track("v3", "A", np.array([[5.0, 20.0]]), np.zeros(1)),
    ]
    row, nearest, within = split_leakage("val", val, train, ROI)
    assert nearest["v1"][0] == pytest.approx(3.0)
    assert nearest["v2"][0] == pytest.approx(25.0)
    assert nearest["v3"][0] == pytest.approx(math.hypot(5, 20))
    assert within["v1"].tolist() == [True] and within["v2"].tolist() == [True]
    assert within["v3"].tolist() == [False]
    assert row.share_within_5m == pytest.approx(1 / 3)
    assert row.share_within_roi == pytest.approx(2 / 3)
    assert row.median_nearest_m == pytest.approx(math.hypot(5, 20))
    # The ROI follows the training sample's heading: turned by 90°, v2 is 35 m to its left.
    turned = [Track("t", "A", train[0].xy, np.full(2, math.pi / 2))]
    _, _, within_turned = split_leakage("val", val, turned, ROI)
    assert within_turned["v2"].tolist() == [False]


def test_a_city_without_training_samples_has_no_median() -> None:
    train = [Track("t", "A", np.zeros((1, 2)), np.zeros(1))]
    row, nearest, _ = split_leakage(
        "val", [Track("v", "B", np.zeros((2, 2)), np.zeros(2))], train, ROI
    )
    assert np.isinf(nearest["v"]).all()
    assert row.median_nearest_m is None and row.share_within_5m == 0.0


def test_assign_splits_counts_missing_and_excluded() -> None:
    lists = published_splits("av2", "streammapnet")
    present = [lists.names("val")[0], lists.excluded[0], "not-a-listed-log"]
    assignment = assign_splits("streammapnet", "av2", present, {})
    assert assignment.names("val") == (lists.names("val")[0],)
    assert assignment.names("train") == ()
    assert assignment.excluded == (lists.excluded[0],)
    assert len(assignment.missing["val"]) == 148
    assert any("148 listed logs" in note for note in assignment.notes("val"))
