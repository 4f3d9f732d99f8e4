"""Quality's check that the actor is gone: a hand detector on the valid composite frames."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from embodiswap.models.hands.lifting import Detection
from embodiswap.models.hands.mediapipe import DEFAULT_MODEL_PATH
from embodiswap.storage.video import pinhole_from_fov, read_video
from embodiswap.tasks.quality import hands_left, left_hand_boxes, looks_for_hands_left
from embodiswap.tasks.settings import PipelineSettings


def _det(u0: float, v0: float) -> Detection:
    uv = np.stack(np.meshgrid(np.linspace(u0, u0 + 6, 7), np.linspace(v0, v0 + 2, 3)), -1).reshape(-1, 2)
    return Detection(0, uv, np.zeros((21, 3)), 0.9, 0.0, 0.0)


def test_a_hand_counts_as_left_on_the_actors_place_not_on_the_robot_or_the_scene():
    place = np.zeros((4, 20, 20), bool)
    place[:, :10, :10] = True
    robot = np.zeros_like(place)
    robot[2, :10, :10] = True
    dets = [[_det(1, 1)], [_det(12, 12)], [_det(1, 1)], []]  # on the actor; on the scene; on the robot; none
    assert left_hand_boxes(dets, place, robot) == [[[1, 1, 7, 3]], [], [], []]  # the keypoints' extent, pixels
    half = [[_det(6, 1)]]  # keypoints u 6..12: 4 of 7 columns on the actor's place
    assert left_hand_boxes(half, place[:1], robot[:1]) == [[[6, 1, 12, 3]]]


def test_the_check_runs_on_real_video_runs_or_when_asked():
    base = PipelineSettings()
    assert not looks_for_hands_left(base)  # annotations backends (synthetic, zero-shot)
    assert looks_for_hands_left(base.with_backends({"hands": "mediapipe"}))
    assert looks_for_hands_left(PipelineSettings(quality={"hands_left": "on"}))
    assert not looks_for_hands_left(PipelineSettings(quality={"hands_left": "off"}).with_backends({"hands": "mediapipe"}))


class _Ctx:
    """What `hands_left` reads of a step context: the clip's frames by name, in chunks."""

    def __init__(self, arrays: dict[str, np.ndarray], K: np.ndarray, chunk: int = 2):
        T, H, W = arrays["segment/mask"].shape
        self.arrays, self.T, self.chunk = arrays, T, chunk
        self.clip = SimpleNamespace(id="photo", info=SimpleNamespace(K=K.tolist(), size=(W, H), fps=30.0),
                                    has_array=lambda name: name in arrays)

    def read(self, name: str, frames: slice | None = None) -> np.ndarray:
        return self.arrays[name] if frames is None else self.arrays[name][frames]

    def chunks(self) -> list[slice]:
        return [slice(a, min(a + self.chunk, self.T)) for a in range(0, self.T, self.chunk)]


@pytest.mark.skipif(not DEFAULT_MODEL_PATH.is_file(), reason=f"{DEFAULT_MODEL_PATH} missing: run `make mediapipe-model`")
def test_the_real_hand_of_a_photo_is_found_where_the_actor_was(shared_data):
    rgb, _ = read_video(shared_data / "images" / "wilor_ego_kitchen.jpg")  # the right hand holds tongs, right of centre
    T, (H, W) = 3, rgb.shape[1:3]
    frames = np.repeat(rgb, T, axis=0)
    on_hand = np.zeros((T, H, W), bool)
    on_hand[:, :, W // 2:] = True  # the actor's mask over the right half
    elsewhere = np.zeros_like(on_hand)
    elsewhere[:, :, : W // 8] = True
    valid = np.array([True, False, True])
    K = pinhole_from_fov(W, H, 80.0)
    base = {"composite/rgb": frames, "composite/valid": valid, "render/mask": np.zeros_like(on_hand)}
    left = hands_left(_Ctx({**base, "segment/mask": on_hand}, K))
    assert left["hands_left_share"] == 1.0 and left["hands_left_frames"] == [0, 2] and left["hands_left_checked"] == 2
    assert sorted({b[0] for b in left["hands_left_boxes"]}) == [0, 2]
    assert all(W // 2 - 16 <= x0 < x1 < W and 0 <= y0 < y1 < H for _, x0, y0, x1, y1 in left["hands_left_boxes"])
    assert hands_left(_Ctx({**base, "segment/mask": elsewhere}, K))["hands_left_share"] == 0.0
    robot_over = hands_left(_Ctx({**base, "segment/mask": on_hand, "render/mask": on_hand.copy()}, K))
    assert robot_over["hands_left_share"] == 0.0  # the robot drawn there: what the detector sees is the robot
    none = hands_left(_Ctx({**base, "composite/valid": np.zeros(T, bool), "segment/mask": on_hand}, K))
    assert none["hands_left_share"] is None and "no valid composite frame" in none["hands_left_note"]
