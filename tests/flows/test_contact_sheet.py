"""The contact sheet (`embodiswap run --contact-sheet`): source above composite, and the frames
where the quality step found a hand left, boxed."""

from __future__ import annotations

import cv2
import numpy as np

from embodiswap.flows.report import contact_sheet
from embodiswap.storage.dataset import ClipAttrs, Dataset

T, W, H = 6, 64, 48


def _clip(ds: Dataset, cid: str, quality: dict | None) -> None:
    K = [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]]
    clip = ds.create_clip(cid, ClipAttrs(source="test", action="open", hand="right", fps=30.0, K=K, size=(W, H), num_frames=T))
    clip.write_array("source/rgb", np.full((T, H, W, 3), 90, np.uint8))
    clip.write_array("composite/rgb", np.full((T, H, W, 3), 160, np.uint8))
    clip.write_array("composite/valid", np.ones(T, bool))
    if quality is not None:
        clip.update_attrs(quality=quality)


def _red(img: np.ndarray) -> np.ndarray:
    return (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)


def test_hands_left_frames_get_a_row_with_their_boxes(tmp_path):
    ds = Dataset.create(tmp_path / "d.zarr")
    _clip(ds, "a-clean", {"hands_left_share": 0.0, "hands_left_frames": [], "hands_left_boxes": []})
    _clip(ds, "b-left", {"hands_left_share": 0.33, "hands_left_frames": [2, 4], "hands_left_boxes": [[2, 10, 10, 30, 30], [4, 40, 5, 60, 20]]})
    _clip(ds, "c-older", None)  # a dataset from before quality recorded boxes: the plain row only
    tile = 120
    png = contact_sheet(tmp_path / "d.zarr", tmp_path / "sheet.png", frames_per_clip=3, tile_width=tile)
    sheet = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
    row = 2 * int(round(H * tile / W)) + 4  # source over composite, 4 px apart
    assert sheet.shape[0] == 4 * row  # a-clean, b-left, b-left's hands left, c-older
    red_rows = [bool(_red(sheet[i * row:(i + 1) * row]).any()) for i in range(4)]
    assert red_rows == [False, False, True, False]
    left = sheet[2 * row:3 * row]
    half = row // 2
    assert not _red(left[:half]).any()  # the boxes are on the composites, not the sources
    cols = np.flatnonzero(_red(left).any(axis=0))
    k = tile / W
    assert cols.min() >= 10 * k - 3 and cols.max() <= tile + 60 * k + 3  # frame 2's box in the first tile, frame 4's in the second
    assert _red(left[:, :tile]).any() and _red(left[:, tile:2 * tile]).any() and not _red(left[:, 2 * tile:]).any()


def test_oversize_frames_get_a_row(tmp_path):
    from embodiswap.flows.report import oversize_frames

    ds = Dataset.create(tmp_path / "d.zarr")
    _clip(ds, "a-over", {"robot_actor_oversize_frames": [1, 3, 9]})  # frame 9: not in the clip
    _clip(ds, "b-none", {"robot_actor_oversize_frames": []})
    tile = 120
    png = contact_sheet(tmp_path / "d.zarr", tmp_path / "sheet.png", frames_per_clip=3, tile_width=tile)
    sheet = cv2.imread(str(png))
    row = 2 * int(round(H * tile / W)) + 4
    assert sheet.shape[0] == 3 * row  # a-over, its oversize frames, b-none
    over = sheet[row:2 * row]
    assert over[:, :2 * tile].any() and not over[:, 2 * tile:].any()  # two tiles (frames 1 and 3), then padding
    assert oversize_frames({"robot_actor_oversize_frames": list(range(20))}, 20, 4) == [0, 6, 13, 19]
    assert oversize_frames(None, 5, 4) == [] and oversize_frames({"robot_actor_oversize_frames": ["x", 2]}, 5, 4) == [2]
