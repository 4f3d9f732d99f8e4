"""An EPIC-KITCHENS-100 folder made in a test: the HaWoR kitchen clip linked in as a video id,
and annotation rows in the official format (never copied into the repository)."""

from __future__ import annotations

import csv
from pathlib import Path

HEADER = ["narration_id", "participant_id", "video_id", "narration_timestamp", "start_timestamp", "stop_timestamp",
          "start_frame", "stop_frame", "narration", "verb", "verb_class", "noun", "noun_class", "all_nouns", "all_noun_classes"]

# verb classes of the official EPIC_100_verb_classes.csv: 1 put, 2 wash, 3 open
ROWS = [
    ["P01_11_0", "P01", "P01_11", "00:00:00.400", "00:00:00.33", "00:00:00.57", "11", "18", "open cupboard", "open", "3",
     "cupboard", "3", "['cupboard']", "[3]"],
    ["P01_11_1", "P01", "P01_11", "00:00:02.100", "00:00:02.00", "00:00:02.23", "61", "68", "put down plate", "put-down", "1",
     "plate", "2", "['plate']", "[2]"],
    ["P01_11_2", "P01", "P01_11", "00:00:03.100", "00:00:03.00", "00:00:03.33", "91", "100", "wash plate", "wash", "2",
     "plate", "2", "['plate']", "[2]"],
]


def write_annotations(path: Path, rows: list[list[str]]) -> Path:
    """An annotation CSV with the official header."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER)
        w.writerows(rows)
    return path


def make_epic_root(tmp_path: Path, shared_data: Path, *, video_id: str = "P01_11") -> Path:
    """<tmp>/epic/P01/videos/P01_11.MP4 -> the HaWoR clip (1920x1080, 30 fps, 121 frames)."""
    root = tmp_path / "epic"
    participant = video_id.split("_")[0]
    (root / participant / "videos").mkdir(parents=True, exist_ok=True)
    link = root / participant / "videos" / f"{video_id}.MP4"
    if not link.exists():
        link.symlink_to(shared_data / "video" / "hawor_kitchen_plate.mp4")
    return root
