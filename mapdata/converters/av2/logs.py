"""Which logs of an AV2 split folder are converted: found, sorted, the failed list left out.

Folders that hold no log (empty, or without `map/` and the pose file) are counted and named,
never skipped silently.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mapdata.converters.av2.frames import POSES_FILE
from mapdata.errors import InputError

# Logs the baseline drops for broken maps (docs/gt_rules.md "Argoverse 2 rules").
FAILED_LOGS: tuple[str, ...] = (
    "75e8adad-50a6-3245-8726-5e612db3d165",
    "54bc6dbc-ebfb-3fba-b5b3-57f88b4b79ca",
    "af170aac-8465-3d7b-82c5-64147e94af7d",
    "6e106cf8-f6dd-38f6-89c8-9be7a71e7275",
    "01bb304d-7bd8-35f8-bbef-7086b688e35e",
    "453e5558-6363-38e3-bf9b-42b5ba0a6f1d",
)


@dataclass(frozen=True)
class SplitListing:
    """The logs of one split folder, the failed-list logs left out, the folders that are no log."""

    split_dir: Path
    dataset_root: Path
    log_dirs: tuple[Path, ...]
    excluded: tuple[str, ...]
    not_logs: tuple[str, ...]

    def notes(self) -> tuple[str, ...]:
        """Summary lines for what was left out, counted and named."""
        notes = []
        if self.excluded:
            notes.append(f"excluded {len(self.excluded)} failed-list logs")
        if self.not_logs:
            names = ", ".join(self.not_logs)
            notes.append(f"skipped {len(self.not_logs)} folders that hold no log ({names})")
        return tuple(notes)


def is_log_dir(path: Path) -> bool:
    """A log folder has a `map/` folder or the ego-pose file."""
    return path.is_dir() and ((path / "map").is_dir() or (path / POSES_FILE).is_file())


def find_split(root: Path, split: str) -> tuple[Path, Path]:
    """(split folder, dataset root): ROOT holds split folders, or ROOT is the split folder.

    A split folder given as ROOT must be named SPLIT (the sample ids and camera paths say so).
    """
    root = Path(root)
    if (root / split).is_dir():
        return root / split, root
    if root.is_dir() and any(is_log_dir(p) for p in root.iterdir()):
        if root.name != split:
            raise InputError(root, split, f"this split folder is {root.name!r}, not {split!r}")
        return root, root.parent
    raise InputError(root, split, f"neither a split folder nor a dataset root with {split}/")


def list_logs(root: Path, split: str, include_failed_logs: bool = False) -> SplitListing:
    """Log folders of the split, sorted by log id; the baseline's failed logs left out."""
    split_dir, dataset_root = find_split(root, split)
    folders = sorted((p for p in split_dir.iterdir() if p.is_dir()), key=lambda p: p.name)
    logs = [p for p in folders if is_log_dir(p)]
    not_logs = tuple(p.name for p in folders if not is_log_dir(p))
    excluded = () if include_failed_logs else tuple(p.name for p in logs if p.name in FAILED_LOGS)
    kept = tuple(p for p in logs if p.name not in excluded)
    return SplitListing(split_dir, dataset_root, kept, excluded, not_logs)
