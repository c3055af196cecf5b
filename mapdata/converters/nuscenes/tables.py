"""The nuScenes tables: the dataroot check, table reading (big tables record by record), poses.

Every failure names the table file and, where there is one, the record: a table that is not
a JSON list, broken JSON, a pose with a NaN or inf, a record pointing at a missing token.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mapdata.converters.nuscenes.profile import PROFILE
from mapdata.errors import InputError

SPLITS = ("train", "val", "test", "mini_train", "mini_val")
TABLES = (
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
)

# The six cameras of a nuScenes sample, in the baseline's (and the info pickle's) order.
CAMERAS = PROFILE.cameras


def check_dataroot(root: str | Path, version: str) -> Path:
    """The table folder of `version` under `root`, with all 13 tables; else InputError."""
    table_root = Path(root) / version
    if not table_root.is_dir():
        found = (
            sorted(p.name for p in Path(root).glob("v*") if p.is_dir())
            if Path(root).is_dir()
            else []
        )
        raise InputError(
            table_root, None, f"no nuScenes version folder {version!r} (found {found})"
        )
    for table in TABLES:
        if not (table_root / f"{table}.json").is_file():
            raise InputError(table_root / f"{table}.json", None, "missing nuScenes table")
    return table_root


def split_scene_names(split: str, version: str) -> list[str]:
    """Official scene names of a split (the devkit's `create_splits_scenes()`), checked
    against the version; read from the devkit's split lists without importing the devkit."""
    if split not in SPLITS:
        raise ValueError(f"unknown nuScenes split {split!r}; expected one of {SPLITS}")
    expected = {"train": "trainval", "val": "trainval", "test": "test"}.get(split, "mini")
    if not version.endswith(expected):
        raise ValueError(f"split {split!r} needs a *-{expected} version, got {version!r}")
    return official_split_lists()[split]


# How nuscenes/utils/splits.py defines `train` from its two list literals.
_TRAIN = "list(sorted(set(train_detect + train_track)))"


def official_split_lists(path: Path | None = None) -> dict[str, list[str]]:
    """split -> scene names of every split in SPLITS, as `create_splits_scenes()` returns
    them, from the module-level list literals of the devkit's `nuscenes/utils/splits.py`
    (`path`: that file by default), parsed with `ast` and never executed: importing it
    imports the whole devkit package (matplotlib, scikit-learn, ...), seconds per command.
    InputError naming the file when it is missing or does not define the lists so."""
    path = path or devkit_splits_file()
    try:
        module = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except (OSError, UnicodeDecodeError, SyntaxError) as error:
        raise InputError(path, None, f"cannot read the nuScenes split lists: {error}") from error
    lists: dict[str, list[str]] = {}
    train = None
    for statement in module.body:
        if not (
            isinstance(statement, ast.Assign)
            and len(statement.targets) == 1
            and isinstance(statement.targets[0], ast.Name)
        ):
            continue
        name = statement.targets[0].id
        if name == "train":
            train = ast.unparse(statement.value)
        elif isinstance(statement.value, ast.List) and all(
            isinstance(item, ast.Constant) and isinstance(item.value, str)
            for item in statement.value.elts
        ):
            lists[name] = [item.value for item in statement.value.elts]  # type: ignore[union-attr]
    if train != _TRAIN:
        raise InputError(path, "train", f"expected train = {_TRAIN}, found {train}")
    missing = [name for name in ("train_detect", "train_track", *SPLITS[1:]) if name not in lists]
    if missing:
        raise InputError(path, None, f"no list literal of scene names for {missing}")
    lists["train"] = sorted(set(lists["train_detect"] + lists["train_track"]))
    return {split: lists[split] for split in SPLITS}


def devkit_splits_file() -> Path:
    """The installed devkit's nuscenes/utils/splits.py, found without importing the package
    (find_spec of a top-level name does not run its __init__)."""
    spec = importlib.util.find_spec("nuscenes")
    if spec is None or not spec.submodule_search_locations:
        raise InputError(
            "nuscenes/utils/splits.py", None, "not found: the nuscenes-devkit is not installed"
        )
    return Path(next(iter(spec.submodule_search_locations))) / "utils" / "splits.py"


def read_table(path: Path) -> list[dict[str, Any]]:
    """One table: a JSON list of records (objects); InputError naming the file otherwise."""
    try:
        with open(path) as f:
            table = json.load(f)
    except json.JSONDecodeError as error:
        raise InputError(path, None, f"not valid JSON: {error}") from error
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(path, None, f"unreadable table: {error}") from error
    if not isinstance(table, list):
        raise InputError(path, None, "a nuScenes table must be a JSON list of records")
    for index, record in enumerate(table):
        if not isinstance(record, dict):
            raise InputError(path, f"record {index}", "a table record must be a JSON object")
    return table


# Big tables (sample_data, ego_pose: 2.6 M records each in v1.0-trainval) are parsed in chunks
# of this many characters, record by record, so no process ever holds one whole.
_CHUNK = 1 << 24
_LOOKAHEAD = 1 << 20  # refill before a record when fewer characters than this are left
_WHITESPACE = re.compile(r"[ \t\n\r]*")
_SEPARATOR = re.compile(r"[ \t\n\r]*,[ \t\n\r]*(?=\{)")  # between two records


@dataclass(frozen=True)
class RawSkip:
    """Records to skip undecoded: those whose raw text shows that field `name` has a value the
    caller would drop. The field's raw JSON text (a string with its quotes, a number, true,
    false or null; None when the record has no such field) drops the record when it is in
    `values` (`listed` true) or when it is not (`listed` false): no function call per record.

    Only a plain flat record is judged from its text: one without a backslash, whose first
    '}' is followed by a ',' and the next record's '{' and has an even number of quotes
    before it (so it closes the record, which holds no nested object), naming the field at
    most once, as a key with a plain value. Every other record (the table's last one among
    them) is decoded and checked in full. Of a skipped record only that shape is checked,
    not the JSON syntax inside it; the list's syntax between records is checked.
    """

    name: str
    values: frozenset[str | None]
    listed: bool

    def skip_run(self, text: str, start: int, stop: int) -> tuple[int, int]:
        """Pass over the plain flat records to skip from text[start] (a record's '{') on,
        ending before `stop` (no backslash before it), and the separators between them: the
        number skipped and the index just after the last one's '}'. One loop of str methods
        per record (a few passes over its characters, no objects built), cheaper than
        decoding it."""
        key = f'"{self.name}"'
        find, count, values, listed = text.find, text.count, self.values, self.listed
        skipped, after = 0, start
        while 0 <= (end := find("}", start)) < stop:
            separator = _SEPARATOR.match(text, end + 1)
            if separator is None:
                break
            at = find(key, start, end)
            if at < 0:
                if count('"', start, end) % 2 or (None in values) is not listed:
                    break
            else:
                if count('"', start, at) % 2 or count('"', at, end) % 2:
                    break
                if find(key, at + 1, end) >= 0:
                    break
                value = _RAW_VALUE.match(text, at + len(key), end + 1)
                if value is None or (value.group(1) in values) is not listed:
                    break
            skipped += 1
            after = end + 1
            start = separator.end()
        return skipped, after


_RAW_VALUE = re.compile(
    r'[ \t\n\r]*:[ \t\n\r]*("[^"\\\x00-\x1f]*"|true|false|null'
    r"|-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)[ \t\n\r]*[,}]"
)


def iter_table(path: Path, skip: RawSkip | None = None) -> Iterator[dict[str, Any]]:
    """The records of one table in file order, parsed in 16 M-character chunks; the same
    errors as `read_table` (broken JSON, not a list, a record that is not an object).
    With `skip`, the plain flat records it recognises as dropped are passed over undecoded."""
    try:
        with open(path, encoding="utf-8") as file:
            yield from _ChunkedList(path, file).records(skip)
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(path, None, f"unreadable table: {error}") from error


class _ChunkedList:
    """A JSON list read from a text file chunk by chunk, its elements decoded one at a time."""

    def __init__(self, path: Path, file: TextIO) -> None:
        self.path = path
        self.file = file
        self.buffer = file.read(_CHUNK)
        self.pos = 0
        self.consumed = 0  # characters dropped from the front of the buffer
        self.eof = not self.buffer
        self.escape = -1  # where the buffer's next backslash is, once looked for

    def _refill(self, grow: bool = False) -> bool:
        """Append the next chunk (dropping what was parsed; with `grow` as much as the buffer
        holds, so a value retried after each refill costs O(size) in all); False at the end
        of the file."""
        if self.eof:
            return False
        more = self.file.read(max(_CHUNK, len(self.buffer) - self.pos) if grow else _CHUNK)
        if not more:
            self.eof = True
            return False
        self.consumed += self.pos
        self.buffer = self.buffer[self.pos :] + more
        self.pos = 0
        self.escape = -1
        return True

    def _invalid(self, message: str, pos: int) -> InputError:
        where = self.consumed + pos
        return InputError(self.path, None, f"not valid JSON: {message} (character {where})")

    def _skip_whitespace(self) -> str:
        """The next non-blank character ('' at the end of the file), refilling as needed."""
        while True:
            if len(self.buffer) - self.pos < _LOOKAHEAD:
                self._refill()
            blank = _WHITESPACE.match(self.buffer, self.pos)
            self.pos = blank.end() if blank else self.pos
            if self.pos < len(self.buffer) or not self._refill():
                return self.buffer[self.pos : self.pos + 1]

    def _value(self, scan: Any) -> Any:
        """The JSON value at the current position, refilling when it does not parse: a value
        cut off by the chunk's end parses once the rest is read; broken JSON is reported when
        the whole rest of the file did not help (only a broken table is read whole)."""
        while True:
            try:
                value, self.pos = scan(self.buffer, self.pos)
                return value
            except StopIteration as stop:  # no value starts here
                if not self._refill(grow=True):
                    raise self._invalid("expected a record", stop.value) from None
            except json.JSONDecodeError as error:
                if not self._refill(grow=True):
                    raise self._invalid(error.msg, error.pos) from None

    def _skip_records(self, skip: RawSkip) -> int:
        """Pass over the records from the current position (a '{') on that `skip` skips, with
        the separators between them; the number skipped (the position is then just after the
        last one's '}'; 0: the record here is to be decoded, the position unchanged)."""
        if self.escape < self.pos:  # the buffer's next backslash: no record before it has one
            found = self.buffer.find("\\", self.pos)
            self.escape = len(self.buffer) if found < 0 else found
        skipped, after = skip.skip_run(self.buffer, self.pos, self.escape)
        if skipped:
            self.pos = after
        return skipped

    def records(self, skip: RawSkip | None = None) -> Iterator[dict[str, Any]]:
        if self._skip_whitespace() != "[":
            read_table(self.path)  # raises the error of a document that is not a list
            raise InputError(self.path, None, "a nuScenes table must be a JSON list of records")
        self.pos += 1
        scan = json.JSONDecoder().scan_once
        index = 0
        while (char := self._skip_whitespace()) != "]":
            if index:
                if char != ",":
                    raise self._invalid("expected ',' or ']' after a record", self.pos)
                self.pos += 1
                char = self._skip_whitespace()
            if skip is not None and char == "{" and (skipped := self._skip_records(skip)):
                index += skipped
                continue
            record = self._value(scan)
            if not isinstance(record, dict):
                raise InputError(
                    self.path, f"record {index}", "a table record must be a JSON object"
                )
            yield record
            index += 1
        self.pos += 1
        if self._skip_whitespace():
            raise self._invalid("extra data after the list", self.pos)


def pose_matrix(record: dict[str, Any], table: Path) -> np.ndarray:
    """4x4 transform of an ego_pose / calibrated_sensor record ([w, x, y, z] quaternion).

    InputError naming the table and the record's token for a zero or non-finite rotation or a
    translation that is not 3 finite numbers.
    """
    rotation, translation = record["rotation"], record["translation"]
    norm = 0.0
    if len(rotation) == 4:
        qw, qx, qy, qz = rotation
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)  # summed left to right
    finite = len(translation) == 3 and all(math.isfinite(v) for v in translation)
    if not math.isfinite(norm) or norm < 1e-9 or not finite:
        raise InputError(table, record["token"], f"invalid pose {rotation!r}, {translation!r}")
    w, x, y, z = qw / norm, qx / norm, qy / norm, qz / norm
    tx, ty, tz = translation
    # One array from Python floats (7 of these per sample: a third of the cost of filling
    # an identity); the same floats.
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), tx],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), ty],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), tz],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=np.float64,
    )
