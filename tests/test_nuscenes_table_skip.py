"""tables.iter_table with a RawSkip: the records a caller keeps are exactly those of decoding
every record and filtering in Python, whatever the table's formatting; plain records are
skipped undecoded; decoded records keep every error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.converters.nuscenes import records, tables
from mapdata.converters.nuscenes.tables import RawSkip, iter_table
from mapdata.errors import InputError

# Strings that stress a raw-text reader: braces, quotes, backslashes, the field names
# themselves, unicode (escaped or not, as ensure_ascii decides).
_tricky = st.sampled_from(
    ["}", "{", '"', "\\", '"is_key_frame": false', '"token": "a"', "},{", "é", "日本", "\u2028"]
)
_strings = st.lists(_tricky | st.text(max_size=4), max_size=4).map("".join)
_scalars = (
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats(-1e9, 1e9) | _strings
)
_values = (
    _scalars | st.lists(_scalars, max_size=3) | st.dictionaries(_strings, _scalars, max_size=2)
)
_TOKENS = [f"{i:032x}" for i in range(6)]
_is_key_frame = st.sampled_from([True, False, None, 0, 1, "", "yes", []])


@st.composite
def _record(draw: st.DrawFn) -> dict[str, Any]:
    fields: dict[str, Any] = draw(st.dictionaries(_strings, _values, max_size=4))
    if draw(st.booleans()):
        fields["is_key_frame"] = draw(_is_key_frame)
    if draw(st.integers(0, 5)):
        fields["token"] = draw(st.sampled_from(_TOKENS) | _strings | st.integers())
    names = draw(st.permutations(list(fields)))  # key order
    return {name: fields[name] for name in names}


_formats = st.fixed_dictionaries(
    {
        "indent": st.sampled_from([None, 0, 2, "\t"]),
        "separators": st.sampled_from([None, (",", ":"), (", ", ": "), (" ,", " : ")]),
        "ensure_ascii": st.booleans(),
    }
)


def _write(path: Path, table: list[dict[str, Any]], layout: dict[str, Any]) -> str:
    text = json.dumps(table, **layout)
    path.write_text(text, encoding="utf-8")
    return text


def _key_frame(record: dict[str, Any]) -> bool:
    return bool(record.get("is_key_frame"))  # the filter of records._key_frame_data


@settings(max_examples=150, deadline=None)
@given(
    table=st.lists(_record(), max_size=30),
    layout=_formats,
    wanted=st.sets(st.sampled_from(_TOKENS)),
    chunk=st.integers(1, 300),
    lookahead=st.integers(0, 40),
)
def test_kept_records_equal_decoding_everything(
    tmp_path_factory: pytest.TempPathFactory,
    table: list[dict[str, Any]],
    layout: dict[str, Any],
    wanted: set[str],
    chunk: int,
    lookahead: int,
) -> None:
    path = tmp_path_factory.mktemp("t") / "sample_data.json"
    decoded = json.loads(_write(path, table, layout))

    def wanted_pose(record: dict[str, Any]) -> bool:  # the filter of records._poses
        return record.get("token") in wanted

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tables, "_CHUNK", chunk)
        patch.setattr(tables, "_LOOKAHEAD", lookahead)
        sweeps_skipped = list(iter_table(path, records._SWEEPS))
        poses_skipped = list(iter_table(path, records._unwanted_poses(wanted)))
    assert [r for r in sweeps_skipped if _key_frame(r)] == [r for r in decoded if _key_frame(r)]
    assert [r for r in poses_skipped if wanted_pose(r)] == [r for r in decoded if wanted_pose(r)]


@settings(max_examples=40, deadline=None)
@given(
    flags=st.lists(st.sampled_from([True, False, None, "absent"]), min_size=2, max_size=40),
    spaced=st.booleans(),
)
def test_plain_sweeps_are_not_decoded(
    tmp_path_factory: pytest.TempPathFactory, flags: list[Any], spaced: bool
) -> None:
    """Every plain sweep but the table's last record is passed over: only key frames (and
    the last record) come out of the reader."""
    table = [
        {"token": _TOKENS[i % 6], "filename": f"sweeps/{i}.bin"}
        | ({} if flag == "absent" else {"is_key_frame": flag})
        for i, flag in enumerate(flags)
    ]
    path = tmp_path_factory.mktemp("t") / "sample_data.json"
    _write(path, table, {"indent": 1 if spaced else None})
    expected = [r for r in table[:-1] if r.get("is_key_frame")] + table[-1:]
    assert list(iter_table(path, records._SWEEPS)) == expected


def test_a_named_field_twice_is_decoded(tmp_path: Path) -> None:
    """json keeps the last of a duplicated key: such a record is decoded, not judged by text."""
    path = tmp_path / "sample_data.json"
    path.write_text('[{"is_key_frame": false, "is_key_frame": true, "a": 1}, {"a": 2}]')
    assert list(iter_table(path, records._SWEEPS)) == [{"is_key_frame": True, "a": 1}, {"a": 2}]


def test_pose_without_token_is_decoded_and_reported(tmp_path: Path) -> None:
    """A pose record lacking its token is not skipped: `_poses` names it."""
    table_root = tmp_path / "v1.0-mini"
    table_root.mkdir()
    (table_root / "ego_pose.json").write_text(
        '[{"token": "a", "rotation": [1, 0, 0, 0], "translation": [0, 0, 0]},'
        ' {"rotation": [1, 0, 0, 0]}, {"token": "b"}]'
    )
    with pytest.raises(InputError, match=r"ego_pose\.json.*lacks 'token'"):
        records._poses(table_root, {"zz"})


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('[{"is_key_frame": false}, {"is_key_frame": tru}]', "not valid JSON"),
        ('[{"is_key_frame": false}, {"is_key_frame": true}, 7]', "[record 2]: a table record"),
        ('[{"is_key_frame": false} {"is_key_frame": false}]', "expected ',' or ']'"),
        ('[{"is_key_frame": false}, {"is_key_frame": false},]', "not valid JSON"),
        ('[{"is_key_frame": false}, {"is_key_frame": false}] x', "extra data"),
        ('[{"is_key_frame": false}, {"is_key_frame": false}', "not valid JSON"),
    ],
)
def test_errors_around_skipped_records(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "sample_data.json"
    path.write_text(text)
    with pytest.raises(InputError, match=r"sample_data\.json") as raised:
        list(iter_table(path, records._SWEEPS))
    assert problem in str(raised.value)


def test_inside_of_a_skipped_record_is_not_checked(tmp_path: Path) -> None:
    """The documented limit: a plain sweep is recognised by its shape, its values are not
    parsed (a decoding reader would report this table as broken JSON)."""
    path = tmp_path / "sample_data.json"
    path.write_text('[{"is_key_frame": false, "x": tru}, {"is_key_frame": true}]')
    assert list(iter_table(path, records._SWEEPS)) == [{"is_key_frame": True}]
    with pytest.raises(InputError, match="not valid JSON"):
        list(iter_table(path))


def test_skip_on_a_custom_field(tmp_path: Path) -> None:
    skip = RawSkip("kind", frozenset(['"sweep"']), listed=True)
    path = tmp_path / "t.json"
    path.write_text('[{"kind": "sweep", "n": 1}, {"kind": "key", "n": 2}, {"n": 3}]')
    assert [r["n"] for r in iter_table(path, skip)] == [2, 3]


def test_poses_of_a_number_token_are_all_decoded(tmp_path: Path) -> None:
    """A wanted token that is not a string has no single raw form: no pose is skipped."""
    table_root = tmp_path / "v1.0-mini"
    table_root.mkdir()
    (table_root / "ego_pose.json").write_text(
        '[{"token": 5.0, "rotation": [1, 0, 0, 0], "translation": [0, 0, 0]}, {"token": "b"}]'
    )
    assert records._unwanted_poses({5, "b"}) is None
    assert list(records._poses(table_root, {5})) == [5.0]
